"""Leaves traced across the cut on rounded periods: the grids close into quads, and across a boundary."""
from __future__ import annotations

import numpy as np
import pytest

from geometry.strips.quads import quad_areas
from geometry.strips.tracing import genus_grid
from tests.geometry.strip_maps import flat_annulus_map, torus_map


def _euler_of_grid(g):
    P = len(g["points"])
    return P - int((g["east"] >= 0).sum()) - int((g["north"] >= 0).sum()) + len(g["cells"])


@pytest.mark.parametrize("n_s, n_t", [(20, 8), (23, 7)])
def test_traced_grid_of_a_torus_closes_into_quads(n_s, n_t):
    # The flat torus 2 pi x 2.22 i: with spacings dividing the periods the grid is exact; with
    # spacings that do not, the periods are rounded and the cut lines still close.
    cmap = torus_map(nu=80, nv=30)
    P1, P2 = cmap.periods
    h_s, h_t = abs(P1) / n_s, abs(P2) / n_t
    if (n_s, n_t) == (23, 7):
        h_s, h_t = h_s * 1.013, h_t * 0.987
    g = genus_grid(cmap.V, cmap.F, cmap.uv, h_s, h_t, cmap.periods)
    assert (g["east"] >= 0).all() and (g["north"] >= 0).all()  # no walker lost
    assert _euler_of_grid(g) == 0  # V - E + F of the torus, every cell a quad
    assert len(g["cells"]) == len(g["points"]) == n_s * n_t
    # Each crossing has one east and one north neighbour, and each is someone's.
    assert len(np.unique(g["east"])) == len(g["points"]) == len(np.unique(g["north"]))
    if (n_s, n_t) == (20, 8):
        assert g["rounding"] < 1e-6
    else:
        assert 0.05 < g["rounding"] < 0.5


@pytest.mark.parametrize("offset", [0.0, 0.37])
def test_traced_grid_closes_cells_cut_by_the_boundary(offset):
    # A flat annulus: its boundary circles are leaves (u = ln r, ln R). Where they fall between two
    # cut lines, the cells there are closed by the points where the cut lines meet the boundary.
    cmap = flat_annulus_map(1.0, 3.0, nu=120, nv=30)
    h_s, h_t = np.log(3) / 7.5, 2 * np.pi / 24
    g = genus_grid(cmap.V, cmap.F, cmap.uv + offset * h_s, h_s, h_t, cmap.periods)
    kinds = np.bincount(g["kind"], minlength=5)
    assert kinds[3] == 24  # one boundary cell per ring of cells at the outer circle
    assert kinds[4] == (24 if offset else 0)  # and at the inner one, unless it is a cut line itself
    Q = g["points"][g["cells"]]
    area = quad_areas(Q).sum()
    assert 0.97 * 8 * np.pi < area <= 8 * np.pi  # the annulus pi (3^2 - 1^2), less the chords
    rho = np.linalg.norm(g["points"][g["crossings"]:, :2], axis=1)  # the boundary points
    # On the boundary polygon (its chords sag 1e-3 inside the circles).
    assert np.all(np.isclose(rho, 1.0, atol=2e-3) | np.isclose(rho, 3.0, atol=2e-3))
