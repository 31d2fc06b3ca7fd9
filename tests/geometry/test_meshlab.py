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
