"""Plain weave: alternation along every strip, odd cycles found and put at the seams."""
from __future__ import annotations

import numpy as np

from geometry.strips.weave import crossing_marks, plain_weave


def _grid_chains(nv, nh, closed_h, closed_v):
    cell = np.arange(nv * nh).reshape(nv, nh)
    chains = [cell[:, k] for k in range(nh)] + [cell[j, :] for j in range(nv)]
    closed = [closed_h] * nh + [closed_v] * nv
    return chains, closed


def _alternates(colour, chain):
    c = colour[np.asarray(chain)]
    return np.all(c[1:] != c[:-1])


def test_open_grid_alternates_everywhere():
    chains, closed = _grid_chains(7, 5, False, False)
    colour, conflicts, odd = plain_weave(35, chains, closed)
    assert conflicts == [] and odd == []
    assert all(_alternates(colour, ch) for ch in chains)
    # It is the checkerboard: (j + k) even or odd.
    j, k = np.divmod(np.arange(35), 5)
    par = (j + k) % 2 == 0
    assert np.all(colour == par) or np.all(colour == ~par)


def test_even_torus_closes_and_odd_torus_floats_at_the_seams():
    chains, closed = _grid_chains(6, 4, True, True)
    colour, conflicts, odd = plain_weave(24, chains, closed)
    assert conflicts == [] and odd == []
    for ch in chains:  # also across the seam
        c = colour[np.append(ch, ch[0])]
        assert np.all(c[1:] != c[:-1])
    chains, closed = _grid_chains(5, 4, True, True)  # h loops cross 5 v strips: odd
    colour, conflicts, odd = plain_weave(20, chains, closed)
    assert sorted(odd) == [0, 1, 2, 3]
    assert len(conflicts) == 4
    for i, a, b in conflicts:
        ch = chains[i]
        assert (a, b) == (ch[-1], ch[0])  # every float of two sits at the seam
    assert all(_alternates(colour, ch) for ch in chains)  # inside the strips all alternate


def test_crossing_marks_carry_partner_and_side():
    marks = crossing_marks(np.array([3, 4]), np.zeros((2, 3)), np.ones((2, 2)), np.array(["v1", "v2"]),
                           np.array([True, False]))
    assert [m["with"] for m in marks] == ["v1", "v2"]
    assert [m["over"] for m in marks] == [True, False]
    assert marks[0]["at2d"] == [1.0, 1.0] and marks[1]["cell"] == 4
