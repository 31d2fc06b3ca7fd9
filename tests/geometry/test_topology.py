"""Topology of meshes built in code and of the shared real meshes; checks for bad surfaces."""
import json

import numpy as np
import pytest

from geometry.errors import InputError
from geometry.mesh_io import read_mesh
from geometry.topology import (boundary_loops, check_mesh, connected_components, edges,
                               keep_largest_component, mesh_topology, orient_faces)
from tests.geometry import meshes
from tests.shared_data import shared_path



@pytest.mark.parametrize("build, expect", [
    (lambda: meshes.flat_rectangle(n_vertices=400)[:2], (1, 1, 0)),
    (lambda: meshes.flat_annulus(n_vertices=400), (0, 2, 0)),
    (lambda: meshes.cone(n_vertices=400), (0, 2, 0)),
    (lambda: meshes.torus(n_vertices=400), (0, 0, 1)),
    (lambda: meshes.double_plate(), (-2, 0, 2)),
    (lambda: meshes.double_plate(nx=80, holes=((10, 20, 8, 22), (30, 40, 8, 22), (50, 70, 8, 22))), (-4, 0, 3)),
    (lambda: meshes.icosphere(2), (2, 0, 0)),
])
def test_builders_topology(build, expect):
    V, F = build()
    check_mesh(V, F)
    t = mesh_topology(V, F)
    assert (t["euler"], t["boundaries"], t["genus"]) == expect
    assert t["components"] == 1 and t["faces"] == len(F)
    assert t["vertices"] - t["edges"] + t["faces"] == t["euler"]


def test_edges_and_boundary_loops_of_annulus():
    V, F = meshes.flat_annulus(r=1, R=2, n_vertices=500)
    E = edges(F)
    assert (E[:, 0] < E[:, 1]).all() and len(np.unique(E, axis=0)) == len(E)
    loops = boundary_loops(F)
    assert len(loops) == 2
    radii = [np.linalg.norm(V[loop, :2], axis=1) for loop in loops]
    assert sorted(round(float(r.mean()), 6) for r in radii) == [1.0, 2.0]
    for loop, r in zip(loops, radii):
        # consecutive vertices are joined by an edge, and the surface is to the left
        step = V[np.roll(loop, -1)] - V[loop]
        assert np.all(np.linalg.norm(step, axis=1) < 0.5)
        area = 0.5 * np.sum(V[loop, 0] * np.roll(V[loop, 1], -1) - np.roll(V[loop, 0], -1) * V[loop, 1])
        assert (area > 0) == (r.mean() > 1.5)  # outer loop counter-clockwise, inner clockwise


def test_components_and_keep_largest():
    V1, F1 = meshes.torus(n_vertices=300)
    V2, F2 = meshes.icosphere(1)
    V = np.concatenate([V2 * 0.1, V1])
    F = np.concatenate([F2, F1 + len(V2)])
    count, labels = connected_components(F)
    assert count == 2 and np.count_nonzero(labels == 0) == len(F1)
    with pytest.raises(InputError, match="2 separate components") as err:
        check_mesh(V, F)
    assert "--keep-largest" in err.value.hint
    Vk, Fk, old = keep_largest_component(V, F)
    assert mesh_topology(Vk, Fk)["genus"] == 1
    np.testing.assert_array_equal(Vk, V[old])


def test_orientation_is_repaired_and_outward():
    V, F = meshes.icosphere(2)
    bad = F.copy()
    rng = np.random.default_rng(3)
    flip = rng.random(len(F)) < 0.3
    bad[flip] = bad[flip][:, ::-1]
    check_mesh(V, bad)  # orientable, only inconsistently oriented
    fixed, ok = orient_faces(bad[:, ::-1], V)
    assert ok
    P = V[fixed]
    vol = np.einsum("ij,ij->i", P[:, 0], np.cross(P[:, 1], P[:, 2])).sum() / 6
    assert vol > 0
    np.testing.assert_array_equal(np.sort(fixed, 1), np.sort(F, 1))


def _moebius(n=40):
    t = np.arange(n) * 2 * np.pi / n
    V = np.concatenate([np.stack([np.cos(t), np.sin(t), 0.2 * np.cos(t / 2)], 1) * [[1, 1, 1]]
                        + np.stack([0.2 * np.cos(t / 2) * np.cos(t), 0.2 * np.cos(t / 2) * np.sin(t),
                                    0.2 * np.sin(t / 2)], 1) * s for s in (-1, 1)])
    i = np.arange(n)
    j = (i + 1) % n
    top_j = np.where(j == 0, j, j + n)  # after a full turn the strip's sides swap
    bot_j = np.where(j == 0, j + n, j)
    F = np.concatenate([np.stack([i, bot_j, i + n], 1), np.stack([i + n, bot_j, top_j], 1)])
    return V, F


@pytest.mark.parametrize("make, words", [
    (lambda: (meshes.flat_rectangle(n_vertices=100)[0],
              np.concatenate([meshes.flat_rectangle(n_vertices=100)[1], [[0, 1, 1]]])), "degenerate"),
    (lambda: (np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0.]]), np.array([[0, 1, 3], [1, 2, 3], [0, 2, 1]])),
     "degenerate"),
    (lambda: (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1.]]),
              np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])), "non-manifold edges"),
    (lambda: (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0.]]),
              np.array([[0, 1, 2], [0, 3, 4]])), "non-manifold vertices"),
    (_moebius, "not orientable"),
])
def test_bad_surfaces(make, words):
    V, F = make()
    with pytest.raises(InputError, match=words):
        check_mesh(V, F, path="x.ply")


def test_two_closed_fans_at_a_vertex_are_non_manifold():
    # Two tetrahedra sharing one apex: every edge is manifold, the apex is not.
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1.]])
    tet = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    F = np.concatenate([tet, np.where(tet == 0, 0, tet + 3)])
    with pytest.raises(InputError, match="non-manifold vertices"):
        check_mesh(V, F)


def test_real_meshes_topology():
    index = json.loads(shared_path("meshes", "index.json").read_text())
    for name, entry in index.items():
        V, F = read_mesh(shared_path("meshes", entry["file"]))
        check_mesh(V, F)
        t = mesh_topology(V, F)
        assert (t["vertices"], t["faces"], t["euler"], t["boundaries"], t["genus"]) == (
            entry["vertices"], entry["faces"], entry["euler"], entry["boundaries"], entry["genus"]), name


def test_prepare_mesh_matches_the_separate_steps():
    V, F = meshes.torus(n_vertices=800)
    rng = np.random.default_rng(5)
    bad = F.copy()
    flip = rng.random(len(F)) < 0.4
    bad[flip] = bad[flip][:, ::-1]
    from geometry.topology import prepare_mesh
    F2, topo = prepare_mesh(V, bad)
    F3, ok = orient_faces(bad, V)
    assert ok
    np.testing.assert_array_equal(F2, F3)
    assert topo == mesh_topology(V, F3)
    Vh, Fh, _ = meshes.flat_rectangle(n_vertices=300)
    Fh2, topo = prepare_mesh(Vh, Fh[:, ::-1])
    assert topo == mesh_topology(Vh, Fh) and len(boundary_loops(Fh2)) == 1
