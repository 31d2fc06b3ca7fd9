"""The rung bound against a torus of revolution, where the sag of every rung is known in closed form,
and what it says of the Kitten's 24 h strips."""
from __future__ import annotations

import math

import numpy as np
import pytest

from geometry.conformal import conformal_map
from geometry.errors import InputError
from geometry.strips.bounds import rung_sag_bound
from tests.geometry.meshes import flat_annulus, torus
from tests.shared_data import needs_shared_meshes, shared_mesh

R, r = 3.0, 1.0


@pytest.fixture(scope="module")
def ring():
    V, F = torus(R, r, n_vertices=8000)
    return conformal_map(V, F), float(np.linalg.norm(np.ptp(V, axis=0)))


def test_h_strips_between_meridians(ring):
    # h cut lines are meridians (levels of t, uniform in the angle around the axis); their rungs
    # are chords of the parallels, which sag most on the outer equator: (R + r)(1 - cos(dtheta/2)).
    cmap, diag = ring
    along, across = 48, 192
    b = rung_sag_bound(cmap, 16, family="h", along=along, across=across)
    tol = 0.01 * diag
    widest = math.floor(across * math.acos(1 - tol / (R + r)) / math.pi)   # grid steps per strip
    expected = math.ceil(across / widest)
    assert abs(b["strips_needed_greedy"] - expected) <= 1
    assert b["strips_needed_at_least"] <= expected
    # 16 equal strips: the best there is (16 divides the grid)
    best = (R + r) * (1 - math.cos(math.pi / 16)) / diag
    assert b["sag_at_n_at_least"] <= best * 1.02
    assert b["sag_at_n_reached"] >= best * 0.98
    assert b["sag_at_n_reached"] == pytest.approx(best, rel=0.05)


def test_v_strips_between_parallels(ring):
    # v cut lines are parallels (levels of s, which is not uniform in the angle phi around the
    # tube); their rungs are chords of the meridian circle, sagging r(1 - cos(dphi/2)) anywhere:
    # the fewest strips split phi evenly, whatever the conformal spacing.
    cmap, diag = ring
    b = rung_sag_bound(cmap, 16, family="v", along=48, across=192)
    dphi = 2 * math.acos(1 - 0.01 * diag / r)
    expected = math.ceil(2 * math.pi / dphi)
    assert expected - 1 <= b["strips_needed_at_least"] <= expected
    assert expected <= b["strips_needed_greedy"] <= expected + 1
    best = r * (1 - math.cos(math.pi / 16)) / diag
    # the grid of levels is even in s, not in phi, and the mesh lies inside the smooth torus
    assert b["sag_at_n_at_least"] <= best * 1.1
    assert b["sag_at_n_reached"] >= best * 0.95


def test_the_bound_needs_a_torus():
    cmap = conformal_map(*flat_annulus(n_vertices=500))   # closed around, open across
    with pytest.raises(InputError, match="torus"):
        rung_sag_bound(cmap, 8)
    with pytest.raises(InputError):
        rung_sag_bound(cmap, 8, family="x")


@pytest.mark.slow
@needs_shared_meshes
def test_no_placement_of_24_kitten_h_strips_is_within_one_percent():
    V, F, _ = shared_mesh("kitten")
    b = rung_sag_bound(conformal_map(V, F), 24, family="h", along=128, across=384)
    # measured: the greedy cover needs 26 at 1% (27 on a 256 x 768 grid), so every placement
    # needs at least 25; no placement of 24 keeps the rungs within 1.08% of the diagonal
    assert b["strips_needed_at_least"] > 24
    assert b["sag_at_n_at_least"] > 0.01
