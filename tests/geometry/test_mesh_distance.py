"""Distance to a mesh against answers worked by hand and against the closest points themselves."""
from __future__ import annotations

import numpy as np
import pytest

from geometry.errors import InputError
from geometry.mesh_distance import MeshDistance, closest_point_triangle, distance_to_mesh, point_triangle_distance
from tests.geometry.meshes import torus


def test_distances_to_one_triangle_in_each_region():
    A, B, C = np.array([0.0, 0, 0]), np.array([2.0, 0, 0]), np.array([0.0, 2, 0])
    P = np.array([[0.5, 0.5, 3.0],    # above the inside: the height
                  [3.0, 0.0, 0.0],    # beyond vertex B
                  [1.0, -1.0, 0.0],   # off edge AB
                  [2.0, 2.0, 0.0],    # off the hypotenuse
                  [-1.0, -1.0, 1.0]])  # beyond vertex A, out of the plane
    truth = [3.0, 1.0, 1.0, np.sqrt(2.0), np.sqrt(3.0)]
    n = len(P)
    assert point_triangle_distance(P, *(np.tile(x, (n, 1)) for x in (A, B, C))) == pytest.approx(truth)
    X, lam = closest_point_triangle(P, *(np.tile(x, (n, 1)) for x in (A, B, C)))
    assert np.linalg.norm(X - P, axis=1) == pytest.approx(truth)
    assert np.allclose(lam.sum(axis=1), 1.0) and (lam >= -1e-12).all()
    assert X[3] == pytest.approx([1.0, 1.0, 0.0])


def test_mesh_distance_is_the_nearest_of_all_faces():
    V, F = torus(n_vertices=300, rng=np.random.default_rng(0))
    rng = np.random.default_rng(1)
    P = rng.uniform(V.min(axis=0) - 2, V.max(axis=0) + 2, size=(300, 3))
    brute = np.min([point_triangle_distance(P, *(np.tile(V[F[f, c]], (len(P), 1)) for c in range(3)))
                    for f in range(len(F))], axis=0)
    # Open3D finds the nearest face in float32: another face within its rounding may come back
    assert MeshDistance(V, F)(P) == pytest.approx(brute, abs=1e-6 * np.ptp(V))
    assert distance_to_mesh(V, F, V[F[:5]].mean(axis=1)) == pytest.approx(0.0, abs=1e-9)


def test_a_face_without_area_is_measured_as_its_segment():
    # a quad folded into a triangle and a line: the line is still paper, but has no plane
    V = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1, 0], [2.0, 0, 0], [3.0, 0, 0]])
    F = np.array([[0, 1, 2], [1, 3, 4]])
    d = MeshDistance(V, F)(np.array([[2.5, 0.5, 0.0], [4.0, 0.0, 0.0]]))
    assert d == pytest.approx([0.5, 1.0])
    with pytest.raises(InputError):
        MeshDistance(V, np.zeros((0, 3), int))
