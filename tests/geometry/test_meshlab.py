"""The pymeshlab adapter: edge length for a vertex count, remeshing a torus, closing small holes only."""
from __future__ import annotations

import numpy as np
import pytest

from geometry import meshlab
from geometry.mesh_quality import triangle_quality
from geometry.topology import mesh_topology

from . import virtual_scan as vs


def test_edge_for_vertices_inverts_an_equilateral_mesh():
    # a closed mesh of n vertices has about 2n equilateral faces of area sqrt(3)/4 L^2
    L, n = 1.5, 10000
    area = 2 * n * np.sqrt(3) / 4 * L ** 2
    assert meshlab.edge_for_vertices(area, n) == pytest.approx(L)


def test_remesh_a_noisy_torus_to_a_vertex_count():
    V, F = vs.torus(nu=200, nv=80)
    V = V + np.random.default_rng(0).normal(0, 0.02, V.shape)
    W, G, report = meshlab.remesh(V, F, target_vertices=2000)
    topo = mesh_topology(W, G)
    assert (topo["genus"], topo["boundaries"], topo["components"]) == (1, 0, 1)
    assert abs(topo["vertices"] / 2000 - 1) < 0.1
    q = triangle_quality(W, G)
    assert q["share_all_angles_25"] >= 0.99 and q["min_angle_deg"] > 15
    assert vs.distances_to(V, F, W).max() < 0.5  # the remesher stays on the surface
    assert meshlab.self_intersections(W, G) == 0
    tm = meshlab.topological_measures(W, G)
    assert tm["non_two_manifold_edges"] == 0 and tm["non_two_manifold_vertices"] == 0


def test_remesh_closes_only_small_holes():
    V, F = vs.torus(nu=120, nv=48, bump=0.0)
    # one small hole (a vertex's fan) and one large (a whole band of the tube)
    small = np.isin(F, [5000]).any(1)
    u = np.repeat(np.arange(120), 48)
    band = np.isin(F, np.flatnonzero((u >= 30) & (u < 36))).any(1)
    W, G, report = meshlab.remesh(V, F[~small & ~band], edge=2.0, max_hole_edges=20)
    topo = mesh_topology(W, G)
    assert report["closed_holes"] == 1
    assert topo["boundaries"] == 2  # the band's two rims stay open
    assert topo["genus"] == 0  # a torus cut through its tube is a cylinder


def test_self_intersections_are_found():
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [0.5, 0.5, -1], [0.5, 0.5, 1], [1.5, 1.5, 0]], float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    assert meshlab.self_intersections(V, F) == 2


def _holed_plate(centres, radius):
    from tests.geometry.meshes import cut_hole, flat_rectangle
    V, F, _ = flat_rectangle(4.0, 2.0, n_vertices=4000, rng=np.random.default_rng(1))
    for c in centres:
        V, F = cut_hole(V, F, np.array([c[0], c[1], 0.0]), radius)
    return V, F


def _area(V, F):
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()


@pytest.mark.parametrize("keep", [0, 1])
def test_fill_holes_closes_all_but_the_longest_and_keeps_the_indices(keep):
    V, F = _holed_plate([(1.0, 1.0), (3.0, 1.0)], 0.3)
    assert mesh_topology(V, F)["boundaries"] == 3
    W, G, report = meshlab.fill_holes(V, F, keep=keep)
    assert report["filled"] == 3 - keep and len(report["kept_mm"]) == keep
    assert mesh_topology(W, G)["boundaries"] == keep and mesh_topology(W, G)["genus"] == 0
    np.testing.assert_array_equal(W[:len(V)], V)  # the given vertices and faces keep their indices
    np.testing.assert_array_equal(G[:len(F)], F)
    # Flat, the patches cover the removed disks: the plate's 8 mm^2 again (keep=0 closes the outer
    # edge as well, folding a second plate over the first; measured 0.04% over: patches over the
    # jagged holes' loops may overlap a little, taken from a centre they do not all face).
    full = _area(*_holed_plate([], 0.3))
    assert _area(W, G) == pytest.approx(full * (1 if keep else 2), rel=1e-6 if keep else 1e-3)
    # Patched faces turn the same way as the plate's: no edge is taken twice in one direction.
    half = np.concatenate([G[:, [0, 1]], G[:, [1, 2]], G[:, [2, 0]]])
    assert len(np.unique(half, axis=0)) == len(half)
    if keep == 0:  # closed: every edge once each way
        assert len(np.unique(np.sort(half, axis=1), axis=0)) * 2 == len(half)
