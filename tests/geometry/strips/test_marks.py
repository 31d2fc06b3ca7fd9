"""Crossing marks over one surface point (geometry.strips.marks), on analytic surfaces."""
from __future__ import annotations

import numpy as np

from geometry.strips.marks import meeting_marks, pierce_marks, surface_points
from geometry.raycast import RayScene
from tests.geometry.meshes import icosphere


def _plane(n=10):
    x, y = np.meshgrid(np.linspace(-1, 1, n + 1), np.linspace(-1, 1, n + 1), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    i = np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]
    i = i.ravel()
    F = np.concatenate([np.stack([i, i + n + 1, i + n + 2], 1), np.stack([i, i + n + 2, i + 1], 1)])
    return V, F


def test_a_mark_on_a_tilted_paper_over_a_plane_stands_over_its_point():
    V, F = _plane()
    scene = RayScene(V, F)
    X = np.array([[0.13, -0.21, 0.0]])
    # A quad tilted about the y axis and lifted: its closest point to X is off the vertical
    # through X, the normal line meets it right above X.
    Q3 = np.array([[[-0.5, -0.5, 0.2], [0.5, -0.5, 0.4], [0.5, 0.5, 0.4], [-0.5, 0.5, 0.2]]])
    Q2 = Q3[..., :2] * [np.sqrt(1 + 0.2 ** 2), 1.0]
    at3, at2, pierced = pierce_marks(X, np.array([[0, 0, 1.0]]), Q3[:, None], Q2[:, None],
                                     np.array([[True]]), scene)
    assert pierced.all()
    assert np.allclose(at3[0], [0.13, -0.21, 0.3 + 0.2 * 0.13])
    # The flattened point is the same place on the paper: 0.63 of the way along, 0.29 across.
    assert np.allclose(at2[0], [(0.13 + 0.5) * np.sqrt(1.04) - 0.5 * np.sqrt(1.04), -0.21])


def test_two_papers_around_a_sphere_mark_one_point():
    V, F = icosphere(4, jitter=0.0)
    V = V / np.linalg.norm(V, axis=1, keepdims=True)
    scene = RayScene(V, F)
    rng = np.random.default_rng(3)
    d = rng.normal(size=(40, 3))
    X = d / np.linalg.norm(d, axis=1, keepdims=True)
    # Per crossing two flat papers tangent to spheres of radius 0.97 and 1.04 around a point
    # off X (each paper a square in its tangent plane): their closest points to X lie on
    # different normals, the normal line through X meets both.
    marks_q3, cells = [], []
    for c, x in enumerate(X):
        for r, shift in ((0.97, 0.03), (1.04, -0.02)):
            o = x + shift * np.cross(x, [0.3, 0.5, 0.8])
            o = r * o / np.linalg.norm(o)
            n = o / np.linalg.norm(o)
            u = np.cross(n, [1.0, 0, 0])
            u /= np.linalg.norm(u)
            w = np.cross(n, u)
            h = 0.1
            marks_q3.append([o - h * u - h * w, o + h * u - h * w, o + h * u + h * w, o - h * u + h * w])
            cells.append(c)
    Q3 = np.array(marks_q3)[:, None]
    Q2 = np.zeros(Q3.shape[:-1] + (2,))
    at3, _, apart = meeting_marks(scene, np.array(cells), X, Q3, Q2, np.ones(Q3.shape[:2], bool))
    landed, _ = surface_points(scene, at3)
    gap = np.linalg.norm(landed[0::2] - landed[1::2], axis=1)
    # Within 0.2% of the radius: on the faceted sphere an edge's points have a fan of normals.
    assert gap.max() < 2e-3 and np.allclose(gap, apart, atol=1e-9)
    assert np.linalg.norm(landed - np.repeat(surface_points(scene, X)[0], 2, axis=0), axis=1).max() < 2e-3
    # Marking each paper's closest point to X instead lands the two a good part of the shift apart.
    from geometry.mesh_distance import closest_point_triangle
    T = Q3[:, 0][:, [0, 1, 2]]
    before, _ = surface_points(scene, closest_point_triangle(np.repeat(X, 2, axis=0), T[:, 0], T[:, 1], T[:, 2])[0])
    assert np.median(np.linalg.norm(before[0::2] - before[1::2], axis=1)) > 5 * gap.max()
