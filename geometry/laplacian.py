"""The cotangent Laplacian and the per-face calculus of piecewise-linear 1-forms.

A discrete 1-form is a value on each undirected edge ``E[e] = (i, j)``, ``i < j``, meaning its
integral from ``i`` to ``j``. A closed form is, on each triangle, the differential of a linear
function; its constant gradient there (:func:`face_gradients`) gives the wedge and inner products
of the continuous theory (Gu and Yau's discrete Hodge theory, section 3 of the paper).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["cotan_weights", "laplacian", "incidence", "face_geometry", "face_gradients",
           "edge_signs"]


def cross(a, b):
    """Row-wise cross product of ``(k, 3)`` arrays (several times faster than ``np.cross``)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def face_geometry(V, F):
    """Per-face area ``(m,)`` and unit normal ``(m, 3)``."""
    P = np.asarray(V, dtype=np.float64)[F]
    n = cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    a2 = np.linalg.norm(n, axis=1)
    return 0.5 * a2, n / np.maximum(a2, 1e-300)[:, None]


def cotan_weights(V, F, E, FE):
    """Cotangent weights ``(cot alpha + cot beta) / 2`` per edge ``(e,)``.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    E : (e, 2) int
        Edges (from :func:`geometry.topology.edge_topology`).
    FE : (m, 3) int
        Edge of each face side ``k -> k+1``.
    """
    P = np.asarray(V, dtype=np.float64)[F]
    w = np.zeros(len(E))
    for k in range(3):
        # The angle at corner k+2 faces side k -> k+1.
        c = P[:, (k + 2) % 3]
        a = P[:, k] - c
        b = P[:, (k + 1) % 3] - c
        cot = np.einsum("ij,ij->i", a, b) / np.maximum(np.linalg.norm(cross(a, b), axis=1), 1e-300)
        w += np.bincount(FE[:, k], weights=0.5 * cot, minlength=len(E))
    return w


def incidence(E, n):
    """The coboundary ``d0 : (e, n)`` with ``(d0 f)[e] = f[E[e, 1]] - f[E[e, 0]]``."""
    e = len(E)
    rows = np.repeat(np.arange(e), 2)
    cols = E.reshape(-1)
    vals = np.tile([-1.0, 1.0], e)
    return sp.csr_matrix((vals, (rows, cols)), shape=(e, n))


def laplacian(V, F, E, FE, w=None):
    """Cotangent Laplacian ``L = d0^T W d0`` (positive semi-definite), ``(n, n)`` CSC."""
    n = len(V)
    if w is None:
        w = cotan_weights(V, F, E, FE)
    i, j = E[:, 0], E[:, 1]
    rows = np.concatenate([i, j, i, j])
    cols = np.concatenate([j, i, i, j])
    vals = np.concatenate([-w, -w, w, w])
    return sp.csc_matrix((vals, (rows, cols)), shape=(n, n))


def edge_signs(F, E, FE):
    """``(m, 3)`` +1 where face side ``k -> k+1`` runs along ``E[FE[f, k]]``, else -1."""
    return np.where(F == E[FE, 0], 1.0, -1.0)


def face_gradients(V, F, FE, S, omega, *, return_geometry=False):
    """Constant vector field of a closed 1-form on each face.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    FE : (m, 3) int
    S : (m, 3) float
        :func:`edge_signs`.
    omega : (e,) or (e, k) float
        Edge values of one or ``k`` forms.
    return_geometry : bool
        Also return the face areas and unit normals (as :func:`face_geometry`), computed on
        the way.

    Returns
    -------
    G : (m, 3) or (m, 3, k) float
        The gradient ``g`` in each face with ``g . (p_j - p_i) = omega(i -> j)`` on its sides
        (least squares over the three sides, exact when the form is closed).
    area, normal : (m,), (m, 3) float
        Only with ``return_geometry``.
    """
    omega = np.asarray(omega, dtype=np.float64)
    single = omega.ndim == 1
    if single:
        omega = omega[:, None]
    P = np.asarray(V, dtype=np.float64)[F]
    e1 = P[:, 1] - P[:, 0]
    e2 = P[:, 2] - P[:, 0]
    n = cross(e1, e2)
    a2 = np.einsum("ij,ij->i", n, n)[:, None]
    # Dual basis of (e1, e2) in the face plane: b1 . e1 = 1, b1 . e2 = 0, and so on.
    b1 = cross(e2, n) / a2
    b2 = cross(n, e1) / a2
    d01 = omega[FE[:, 0]] * S[:, 0, None]   # integral 0 -> 1, (m, k)
    d02 = -omega[FE[:, 2]] * S[:, 2, None]  # side 2 runs 2 -> 0
    G = b1[:, :, None] * d01[:, None, :]
    G += b2[:, :, None] * d02[:, None, :]
    G = G[:, :, 0] if single else G
    if not return_geometry:
        return G
    root = np.sqrt(a2)
    return G, 0.5 * root[:, 0], n / np.maximum(root, 1e-300)
