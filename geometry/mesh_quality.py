"""Triangle quality figures that matter for cotangent Laplacians.

A cotangent weight turns negative when the two angles opposite an edge sum to more than pi, and
blows up when an angle goes to zero; the conformal core wants neither. These figures say how far a
mesh is from that: its smallest angle, the share of triangles with a small angle, the share of
triangles whose angles are all comfortable, the share of obtuse triangles and the share of interior
edges with a negative cotangent weight.
"""
from __future__ import annotations

import numpy as np

__all__ = ["triangle_angles", "triangle_quality"]


def triangle_angles(V, F):
    """The three corner angles of every triangle.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int

    Returns
    -------
    A : (m, 3) float64
        ``A[f, k]`` is the angle (rad) at corner ``F[f, k]``; degenerate corners get 0.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    T = V[F]
    A = np.empty((len(F), 3))
    for k in range(3):
        a = T[:, (k + 1) % 3] - T[:, k]
        b = T[:, (k + 2) % 3] - T[:, k]
        cross = np.linalg.norm(np.cross(a, b), axis=1)
        A[:, k] = np.arctan2(cross, np.einsum("ij,ij->i", a, b))
    return A


def _negative_cotan_share(V, F, A):
    cot = 1.0 / np.tan(np.clip(A, 1e-12, np.pi - 1e-12))
    # the edge opposite corner k of face f joins corners k+1 and k+2
    edges = np.concatenate([F[:, [1, 2]], F[:, [2, 0]], F[:, [0, 1]]])
    weights = np.concatenate([cot[:, 0], cot[:, 1], cot[:, 2]])
    edges.sort(axis=1)
    key = edges[:, 0] * (int(edges.max(initial=0)) + 1) + edges[:, 1]
    unique, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    total = np.bincount(inverse, weights=weights, minlength=len(unique))
    interior = counts == 2
    if not interior.any():
        return 0.0
    return float((total[interior] < -1e-12).mean())


def triangle_quality(V, F):
    """Quality figures of a triangle mesh.

    Returns
    -------
    quality : dict
        ``min_angle_deg``, ``max_angle_deg``, ``share_angle_below_20`` (triangles with some angle
        under 20 degrees), ``share_all_angles_25`` (triangles with every angle at least 25
        degrees), ``share_obtuse`` (some angle over 90 degrees), ``share_negative_cotan``
        (interior edges whose cotangent weight is negative), ``mean_edge_mm``.
    """
    F = np.asarray(F, dtype=np.int64)
    if len(F) == 0:
        return {"min_angle_deg": 0.0, "max_angle_deg": 0.0, "share_angle_below_20": 0.0,
                "share_all_angles_25": 0.0, "share_obtuse": 0.0, "share_negative_cotan": 0.0,
                "mean_edge_mm": 0.0}
    A = np.degrees(triangle_angles(V, F))
    smallest, largest = A.min(1), A.max(1)
    V = np.asarray(V, dtype=np.float64)
    e = np.linalg.norm(V[F] - V[np.roll(F, 1, axis=1)], axis=2)
    return {
        "min_angle_deg": float(smallest.min()),
        "max_angle_deg": float(largest.max()),
        "share_angle_below_20": float((smallest < 20).mean()),
        "share_all_angles_25": float((smallest >= 25).mean()),
        "share_obtuse": float((largest > 90).mean()),
        "share_negative_cotan": _negative_cotan_share(V, F, np.radians(A)),
        "mean_edge_mm": float(e.mean()),
    }
