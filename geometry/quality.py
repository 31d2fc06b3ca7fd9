"""How conformal a map is: the quasi-conformal ratio of each triangle and summaries of it."""
from __future__ import annotations

import numpy as np

__all__ = ["quasi_conformal_ratio", "conformality", "flipped_faces"]


def _jacobian_singular_values(V, F, uv):
    """Singular values ``(m, 2)`` (largest first) of each triangle's affine map into the plane."""
    V = np.asarray(V, dtype=np.float64)
    P = V[F]
    e1 = P[:, 1] - P[:, 0]
    e2 = P[:, 2] - P[:, 0]
    # Orthonormal frame of each triangle: x along e1, y in-plane.
    l1 = np.linalg.norm(e1, axis=1)
    x = e1 / l1[:, None]
    n = np.cross(e1, e2)
    y = np.cross(n / np.linalg.norm(n, axis=1)[:, None], x)
    a = np.stack([l1, np.zeros_like(l1)], 1)                    # e1 in the frame
    b = np.stack([np.einsum("ij,ij->i", e2, x), np.einsum("ij,ij->i", e2, y)], 1)
    uv = np.asarray(uv)
    if np.iscomplexobj(uv):
        uv = np.stack([uv.real, uv.imag], -1)                   # (m, 3, 2)
    du1 = uv[:, 1] - uv[:, 0]
    du2 = uv[:, 2] - uv[:, 0]
    S = np.stack([a, b], 2)                                     # columns: frame coords of e1, e2
    T = np.stack([du1, du2], 2)                                 # columns: image of e1, e2
    J = T @ np.linalg.inv(S)
    sv = np.linalg.svd(J, compute_uv=False)
    det = np.linalg.det(J)
    return sv, det


def quasi_conformal_ratio(V, F, uv):
    """Largest over smallest singular value of each triangle's map ``(m,)`` (1 = conformal).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    uv : (m, 3) complex or (m, 3, 2) float
        Image of each face corner.
    """
    sv, _ = _jacobian_singular_values(V, F, uv)
    return sv[:, 0] / np.maximum(sv[:, 1], 1e-300)


def flipped_faces(V, F, uv):
    """Faces whose image is reversed (negative Jacobian determinant), ``(k,)`` int."""
    _, det = _jacobian_singular_values(V, F, uv)
    return np.flatnonzero(det < 0)


def conformality(V, F, uv) -> dict:
    """Area-weighted mean, median and 95th percentile of the quasi-conformal ratio, and flips."""
    q = quasi_conformal_ratio(V, F, uv)
    P = np.asarray(V, dtype=np.float64)[F]
    area = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    finite = np.isfinite(q)
    qa, aa = q[finite], area[finite]
    order = np.argsort(qa)
    cum = np.cumsum(aa[order]) / aa.sum()
    return {"qc_mean": float(np.sum(qa * aa) / aa.sum()),
            "qc_median": float(qa[order][np.searchsorted(cum, 0.5)]),
            "qc_p95": float(qa[order][min(np.searchsorted(cum, 0.95), len(qa) - 1)]),
            "qc_max": float(qa.max()),
            "flipped": int(len(flipped_faces(V, F, uv)))}
