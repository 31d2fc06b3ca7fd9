"""Bordered surfaces through the double cover: boundaries become horizontal leaves."""
import numpy as np
import pytest

from geometry import conformal as conformal_mod
from geometry.conformal import conformal_map
from geometry.double_cover import double_cover, split_boundary_chords
from geometry.topology import boundary_loops, check_mesh, edge_topology, mesh_topology
from tests.geometry import meshes


def _boundary_is_horizontal(cm):
    """Along every boundary edge the image moves horizontally (Im zeta = 0 there)."""
    E, FE, counts = edge_topology(cm.F)
    side = counts[FE] == 1
    f, k = np.nonzero(side)
    step = cm.uv[f, (k + 1) % 3] - cm.uv[f, k]
    assert len(f) > 0
    assert np.abs(step.imag).max() < 1e-8 * np.abs(step).max()


def test_split_and_double_cover_are_closed_manifolds():
    V, F = meshes.holed_plate()
    t = mesh_topology(V, F)
    V1, F1 = split_boundary_chords(V, F)
    E, _, counts = edge_topology(F1)
    on_b = np.zeros(len(V1), bool)
    on_b[E[counts == 1].ravel()] = True
    assert not np.any((counts == 2) & on_b[E[:, 0]] & on_b[E[:, 1]])
    assert len(V1) > len(V)  # the plate's corner cells held chords
    np.testing.assert_array_equal(V1[:len(V)], V)
    dc = double_cover(V1, F1)
    check_mesh(dc.V, dc.F)
    t2 = mesh_topology(dc.V, dc.F)
    assert t2["boundaries"] == 0 and t2["genus"] == 2 * t["genus"] + t["boundaries"] - 1
    np.testing.assert_array_equal(dc.mirror[dc.mirror], np.arange(len(dc.V)))


def test_pair_of_pants():
    V, F = meshes.holed_plate()
    cm = conformal_map(V, F)
    assert cm.case == "bordered"
    assert cm.info["double_cover"]["genus"] == 2
    assert cm.info["double_cover"]["zeros"] == cm.info["double_cover"]["expected_zeros"] == 2
    _boundary_is_horizontal(cm)
    assert cm.info["residuals"]["symmetry"] < 1e-6
    assert cm.info["residuals"]["closed"] < 1e-10


def test_torus_with_a_hole():
    V, F = meshes.torus(3.0, 1.0, n_vertices=3000)
    c = V[0]
    keep = np.linalg.norm(V[F].mean(1) - c, axis=1) > 0.5
    cm = conformal_map(V, F[keep])
    assert cm.case == "bordered"
    t = cm.info["topology"]
    assert (t["genus"], t["boundaries"]) == (1, 1)
    assert cm.info["double_cover"]["zeros"] == 2
    _boundary_is_horizontal(cm)
    assert len(cm.periods) >= 2


def test_double_cover_reproduces_the_annulus_modulus():
    # The bordered method on an annulus: the image is a cylinder of height H and period P.
    r, R = 1.0, 2.5
    V, F = meshes.flat_annulus(r, R, n_vertices=6000, rng=np.random.default_rng(5))
    from geometry.conformal import _Clock
    out = conformal_mod._bordered(V, F, mesh_topology(V, F), _Clock())
    cm_uv, cm_F = out["uv"], out["F"]
    loops = boundary_loops(cm_F)
    heights = [cm_uv.imag[np.isin(cm_F, lp)].mean() for lp in loops]
    H = abs(heights[0] - heights[1])
    P = abs(out["periods"][0])
    assert H / P == pytest.approx(np.log(R / r) / (2 * np.pi), rel=1e-2)
