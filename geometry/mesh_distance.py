"""Distance from points to a triangle mesh, and the closest points of triangles, in float64.

Used wherever a distance to a surface is measured (the strips' quads against the mesh, the rung
sag bound); the nearest face comes from Open3D's bounding-volume hierarchy through
:mod:`geometry.raycast`.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .errors import InputError
from .raycast import RayScene

__all__ = ["MeshDistance", "distance_to_mesh", "point_triangle_distance", "closest_point_triangle",
           "closest_by_edges"]


class MeshDistance:
    """Distance from points to a mesh, with the search structure built once.

    Open3D's bounding-volume hierarchy (:meth:`geometry.raycast.RayScene.nearest_faces`) finds
    the nearest face of each point; the distance to that face is then computed in float64
    (:func:`point_triangle_distance`), so it is exact up to which of two faces within float32
    rounding of each other is taken. A face with no area (a quad that is a triangle folds into one
    and a line) is not a plane: it is left out of the hierarchy and measured as the segment it is.
    """

    def __init__(self, V, F):
        V = np.asarray(V, float)
        F = np.asarray(F, np.int64)
        if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
            raise InputError(f"a distance to a mesh needs faces F (m, 3) with m > 0, got {F.shape}")
        self.A, self.B, self.C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        ab, ac = self.B - self.A, self.C - self.A
        n2 = (np.cross(ab, ac) ** 2).sum(axis=1)
        flat = n2 <= 1e-24 * np.maximum((ab * ab).sum(axis=1) + (ac * ac).sum(axis=1), 1e-300) ** 2
        self._faces = np.flatnonzero(~flat)
        self._scene = RayScene(V, F[self._faces]) if len(self._faces) else None
        # a flat face is the segment between its two farthest corners
        P3 = np.stack([self.A[flat], self.B[flat], self.C[flat]], axis=1)
        pairs = np.array([[0, 1], [1, 2], [2, 0]])
        L = np.linalg.norm(P3[:, pairs[:, 0]] - P3[:, pairs[:, 1]], axis=2)
        far = pairs[np.argmax(L, axis=1)] if len(P3) else np.zeros((0, 2), np.int64)
        rows = np.arange(len(P3))
        self._seg0, self._seg1 = P3[rows, far[:, 0]], P3[rows, far[:, 1]]
        self._seg_tree = cKDTree(0.5 * (self._seg0 + self._seg1)) if len(P3) else None

    def __call__(self, points):
        points = np.asarray(points, float).reshape(-1, 3)
        d = np.full(len(points), np.inf)
        if len(points) == 0:
            return d
        if self._scene is not None:
            f = self._faces[self._scene.nearest_faces(points)]
            d = point_triangle_distance(points, self.A[f], self.B[f], self.C[f])
        if self._seg_tree is not None:
            k = min(4, len(self._seg0))
            _, idx = self._seg_tree.query(points, k=k)
            idx = idx.reshape(len(points), k)
            for c in range(k):
                x, e = self._seg0[idx[:, c]], self._seg1[idx[:, c]] - self._seg0[idx[:, c]]
                u = np.clip(((points - x) * e).sum(axis=1) / np.maximum((e * e).sum(axis=1), 1e-300), 0, 1)
                d = np.minimum(d, np.linalg.norm(points - x - u[:, None] * e, axis=1))
        return d


def distance_to_mesh(V, F, points):
    """Distance from points to the mesh ``(V, F)`` (see :class:`MeshDistance`).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    points : (p, 3) float

    Returns
    -------
    d : (p,) float
    """
    return MeshDistance(V, F)(points)


def point_triangle_distance(P, A, B, C):
    """Exact distance from 3D points to triangles (row by row), ``(k,)``."""
    ab, ac, ap = B - A, C - A, P - A
    n = np.cross(ab, ac)
    nn = np.maximum((n * n).sum(axis=1), 1e-300)
    # Barycentrics of the projection onto the triangle's plane.
    l1 = (np.cross(ap, ac) * n).sum(axis=1) / nn
    l2 = (np.cross(ab, ap) * n).sum(axis=1) / nn
    d = np.abs((ap * n).sum(axis=1)) / np.sqrt(nn)
    out = np.nonzero((l1 < 0) | (l2 < 0) | (l1 + l2 > 1))[0]
    if len(out):
        # Outside the triangle's prism: the nearest point is on an edge.
        Po, best = P[out], np.full(len(out), np.inf)
        for p0, p1 in ((A, B), (B, C), (C, A)):
            x, e = p0[out], p1[out] - p0[out]
            u = np.clip(((Po - x) * e).sum(axis=1) / np.maximum((e * e).sum(axis=1), 1e-300), 0, 1)
            r = Po - x - u[:, None] * e
            best = np.minimum(best, (r * r).sum(axis=1))
        d[out] = np.sqrt(best)
    return d


def closest_point_triangle(P, A, B, C):
    """Closest point of each 3D triangle to each point (row by row), with its barycentrics.

    Returns
    -------
    X : (k, 3) float
    lam : (k, 3) float
        ``X = lam[:, 0] A + lam[:, 1] B + lam[:, 2] C``.
    """
    ab, ac = B - A, C - A
    n = np.cross(ab, ac)
    nn = np.maximum(np.einsum("ij,ij->i", n, n), 1e-300)
    ap = P - A
    # Barycentrics of the projection onto the plane.
    l1 = np.einsum("ij,ij->i", np.cross(ap, ac), n) / nn
    l2 = np.einsum("ij,ij->i", np.cross(ab, ap), n) / nn
    lam = np.stack([1 - l1 - l2, l1, l2], axis=1)
    _, best = closest_by_edges(P, A, B, C, lam)
    X = best[:, :1] * A + best[:, 1:2] * B + best[:, 2:] * C
    return X, best


def closest_by_edges(p, a, b, c, lam):
    """Closest point of each triangle ``(a, b, c)`` to ``p`` (2D or 3D, row by row), given ``lam``,
    the barycentrics of ``p``'s projection into the triangle's plane: the projection itself where
    it falls inside (distance 0 in the plane), else the nearest point on the nearest edge.

    Returns ``(d, lam)``: the in-plane distance and the closest point's barycentrics."""
    inside = lam.min(axis=1) >= 0
    best_d = np.where(inside, 0.0, np.inf)
    best = np.where(inside[:, None], lam, 0.0)
    for i, (x, y) in enumerate(((a, b), (b, c), (c, a))):
        e = y - x
        u = np.clip(np.einsum("ij,ij->i", p - x, e) / np.maximum(np.einsum("ij,ij->i", e, e), 1e-300), 0, 1)
        q = x + u[:, None] * e
        d = np.linalg.norm(p - q, axis=1)
        better = (~inside) & (d < best_d)
        lam_e = np.zeros_like(lam)
        lam_e[:, i] = 1 - u
        lam_e[:, (i + 1) % 3] = u
        best = np.where(better[:, None], lam_e, best)
        best_d = np.where(better, d, best_d)
    return best_d, best
