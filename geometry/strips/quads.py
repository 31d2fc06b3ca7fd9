"""The quads of a strip, each folded along a diagonal into the two triangles that are the paper.

Those triangles are what :mod:`geometry.strips.flatten` unfolds, so nonplanarity, area and distance
to the mesh are all measured on them.
"""
from __future__ import annotations

import numpy as np

__all__ = ["nonplanarity", "fold_diagonal", "quad_triangles", "quad_areas"]


def nonplanarity(Q):
    """Relative distance between the two diagonals of each quad (0 for a planar quad).

    Parameters
    ----------
    Q : (n, 4, 3) float

    Returns
    -------
    rel : (n,) float
        Distance between the lines of the diagonals divided by their mean length.
    """
    d1 = Q[:, 2] - Q[:, 0]
    d2 = Q[:, 3] - Q[:, 1]
    n = np.cross(d1, d2)
    nn = np.linalg.norm(n, axis=1)
    dist = np.abs(np.einsum("ij,ij->i", Q[:, 1] - Q[:, 0], n)) / np.maximum(nn, 1e-300)
    mean = 0.5 * (np.linalg.norm(d1, axis=1) + np.linalg.norm(d2, axis=1))
    return np.where(nn > 1e-300, dist / np.maximum(mean, 1e-300), 0.0)


def fold_diagonal(Q, surface=None) -> np.ndarray:
    """Which diagonal each quad folds along: True for 0-2, False for 1-3.

    Parameters
    ----------
    Q : (n, 4, 3) float
    surface : MeshDistance, optional
        With the mesh, the fold whose diagonal lies nearer the surface (a quad folded the other way
        would bulge away from it); without, or where both are as near, the shorter diagonal.
    """
    d02 = np.linalg.norm(Q[:, 2] - Q[:, 0], axis=1)
    d13 = np.linalg.norm(Q[:, 3] - Q[:, 1], axis=1)
    shorter = d02 <= d13
    if surface is None or len(Q) == 0:
        return shorter
    m = np.concatenate([0.5 * (Q[:, 0] + Q[:, 2]), 0.5 * (Q[:, 1] + Q[:, 3])])
    dist = surface(m)
    a, b = dist[:len(Q)], dist[len(Q):]
    tie = np.abs(a - b) <= 1e-3 * np.maximum(np.minimum(d02, d13), 1e-300)
    return np.where(tie, shorter, a < b)


def quad_triangles(Q, diag02=None):
    """The two triangles each quad folds into.

    Returns
    -------
    T : (n, 2, 3, D) float
    """
    if diag02 is None:
        diag02 = fold_diagonal(Q)
    a = np.where(diag02[:, None, None], Q[:, [0, 1, 2]], Q[:, [0, 1, 3]])
    b = np.where(diag02[:, None, None], Q[:, [0, 2, 3]], Q[:, [1, 2, 3]])
    return np.stack([a, b], axis=1)


def quad_areas(Q, diag02=None):
    """Area of each folded quad (the paper it takes), ``(n,)``."""
    T = quad_triangles(Q, diag02)
    e1 = T[:, :, 1] - T[:, :, 0]
    e2 = T[:, :, 2] - T[:, :, 0]
    if Q.shape[-1] == 2:
        cr = np.abs(e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0])
    else:
        cr = np.linalg.norm(np.cross(e1, e2), axis=-1)
    return 0.5 * cr.sum(axis=1)
