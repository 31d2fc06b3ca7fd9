"""What the strips pipeline does when a placement of cut lines cannot be used (geometry.strips.fallbacks)."""
from __future__ import annotations

import numpy as np

from geometry.strips.fallbacks import guarded_levels, placement_problem


def _density(bins=64):
    # A width density of 1 on [0, 1): even mean widths are even steps, whose widths are known.
    return np.linspace(0.0, 1.0, bins + 1), np.ones(bins)


def test_an_even_placement_is_kept():
    levels = np.linspace(0.0, 1.0, 9)
    out, note = guarded_levels(levels, 0.0, 1.0, False, 8, _density(), "test placement")
    assert note is None and np.array_equal(out, levels)


def test_a_placement_with_a_hole_is_replaced_by_even_widths():
    # 8 strips: seven crammed into the first tenth, one across the rest (0.9 wide, 7.2 times 1/8).
    levels = np.concatenate([np.linspace(0.0, 0.1, 8), [1.0]])
    out, note = guarded_levels(levels, 0.0, 1.0, False, 8, _density(), "test placement")
    assert np.allclose(out, np.linspace(0.0, 1.0, 9))
    assert "test placement not used" in note and "7.2 times" in note


def test_levels_out_of_order_or_outside_are_problems():
    assert placement_problem([0.0, 0.5, 0.4, 1.0], 0.0, 1.0, False, 3) == "cut lines out of order"
    assert placement_problem([-0.5, 0.2, 0.6, 1.0], 0.0, 1.0, False, 3) == "cut lines outside the surface"
    assert placement_problem([0.0, 0.3, 1.0], 0.0, 1.0, True, 3) == "cut lines outside the surface"
    assert placement_problem([0.0, 0.3, 0.6], 0.0, 1.0, True, 3) is None
    assert placement_problem([0.0, np.nan, 1.0], 0.0, 1.0, False, 2) == "cut lines that are not numbers"
    out, note = guarded_levels([0.0, 0.3, 1.2], 0.0, 1.0, True, 3, _density(), "p")
    assert np.allclose(out, [0.0, 1 / 3, 2 / 3]) and "outside the surface" in note


def test_a_wide_strip_that_stays_on_the_surface_is_kept():
    # The same placement, its wide strip measured: flat there (within the tolerance), it is kept;
    # standing off the surface, it is a hole, and the note says by how much.
    levels = np.concatenate([np.linspace(0.0, 0.1, 8), [1.0]])
    asked = []

    def flat(which):
        asked.append(list(which))
        return np.full(len(which), 0.5)

    out, note = guarded_levels(levels, 0.0, 1.0, False, 8, _density(), "p", sag_check=flat, sag_tol=1.0)
    assert note is None and np.array_equal(out, levels) and asked == [[7]]  # only the wide strip
    out, note = guarded_levels(levels, 0.0, 1.0, False, 8, _density(), "p",
                               sag_check=lambda which: np.full(len(which), 3.0), sag_tol=1.0)
    assert np.allclose(out, np.linspace(0.0, 1.0, 9)) and "7.2 times" in note and "stands 3 off" in note
