"""Holomorphic 1-forms from harmonic ones: conjugates by the wedge-product system, the choice of
one form, and its zeros.

On each face a closed 1-form is a constant tangent vector ``g``; the Hodge star turns it by a
right angle, ``*g = n x g``. For a harmonic basis ``omega_1..omega_k`` the wedge matrix
``A_ij = int omega_i ^ omega_j`` and the Gram matrix ``B_ij = int omega_i ^ *omega_j`` give the
conjugates in the same basis, ``*omega_j = sum_i Lambda_ij omega_i`` with ``Lambda = A^-1 B``
(Gu and Yau; section 3 of the paper), and ``omega + i *omega`` is holomorphic.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from .cut_graph import MeshEdges
from .laplacian import cross, face_gradients

__all__ = ["FormGeometry", "form_geometry", "conjugate_matrix", "choose_form", "form_zeros",
           "conjugation_residual", "uniformity", "face_quadratics", "conformal_factor"]


def _rotate(normal, G):
    """``n x g`` for ``normal (m, 3)`` and gradients ``G (m, 3, k)``."""
    n0, n1, n2 = (normal[:, i, None] for i in range(3))
    out = np.empty_like(G)
    out[:, 0] = n1 * G[:, 2] - n2 * G[:, 1]
    out[:, 1] = n2 * G[:, 0] - n0 * G[:, 2]
    out[:, 2] = n0 * G[:, 1] - n1 * G[:, 0]
    return out


class FormGeometry:
    """Per-face gradients of a basis of forms, with the face areas and normals.

    Attributes
    ----------
    G : (m, 3, k) float
        Gradient of each basis form on each face.
    area : (m,) float
    normal : (m, 3) float
    """

    def __init__(self, G, area, normal):
        self.G, self.area, self.normal = G, area, normal

    def wedge(self):
        """``A_ij = sum_f area (g_i x g_j) . n``, ``(k, k)`` antisymmetric."""
        rot = _rotate(self.normal, self.G)  # n x g_j
        # (g_i x g_j) . n = g_i . (g_j x n) = -g_i . (n x g_j)
        return -self._inner(self.G, rot)

    def gram(self):
        """``B_ij = sum_f area g_i . g_j``, ``(k, k)`` symmetric."""
        return self._inner(self.G, self.G)

    def _inner(self, X, Y):
        """``sum_f area X_f^T Y_f`` as one matrix product (BLAS), ``(k, k)``."""
        k = X.shape[2]
        Xa = (X * self.area[:, None, None]).reshape(-1, k)
        return Xa.T @ Y.reshape(-1, k)


def form_geometry(V, F, me: MeshEdges, omega) -> FormGeometry:
    """Face gradients of the forms ``omega (e, k)``."""
    G, area, normal = face_gradients(V, F, me.FE, me.S, omega, return_geometry=True)
    if G.ndim == 2:
        G = G[:, :, None]
    return FormGeometry(G, area, normal)


def conjugate_matrix(fg: FormGeometry):
    """``Lambda (k, k)`` with ``*omega_j = sum_i Lambda_ij omega_i`` in the harmonic basis."""
    A = fg.wedge()
    B = fg.gram()
    return np.linalg.solve(A, B)


def conjugation_residual(fg: FormGeometry, x, Lam) -> float:
    """Relative L2 distance between ``n x grad(omega)`` and the basis conjugate, for ``omega = G x``.

    This is the discretization error of the Hodge star (O(h), largest near zeros).
    """
    g = fg.G @ x
    gs = fg.G @ (Lam @ x)
    rot = cross(fg.normal, g)
    num = np.sum(fg.area * np.sum((rot - gs) ** 2, axis=1))
    den = np.sum(fg.area * np.sum(g ** 2, axis=1))
    return float(np.sqrt(num / max(den, 1e-300)))


def face_quadratics(G, Lam, P):
    """Per-face matrices ``Q_f`` with ``|g|^2 + |*g|^2 = y^T Q_f y`` for ``omega = G P y``.

    Parameters
    ----------
    G : (m, 3, k) float
        Per-face gradients of the harmonic basis.
    Lam : (k, k) float
        Conjugate matrix.
    P : (k, r) float

    Returns
    -------
    Q : (m, r, r) float
    """
    A = G @ P                  # (m, 3, r)
    As = G @ (Lam @ P)
    return np.einsum("fdi,fdj->fij", A, A) + np.einsum("fdi,fdj->fij", As, As)


def conformal_factor(G, Lam, x):
    """``|g|^2 + |*g|^2`` per face for the real form ``omega = G x`` (twice ``|zeta|^2``).

    G : (m, 3, k) float, Lam : (k, k) float, x : (k,) float; returns (m,) float.
    """
    g, gs = G @ x, G @ (Lam @ x)
    return np.sum(g * g, 1) + np.sum(gs * gs, 1)


def uniformity(q, area) -> float:
    """Area-weighted ``mean(q^2) / mean(q)^2`` of the conformal factor ``q`` (1 when uniform)."""
    A = area.sum()
    return float(np.sum(area * q * q) * A / np.sum(area * q) ** 2)


def choose_form(fg: FormGeometry, Lam, P=None, faces=None, rng=None):
    """The real harmonic form ``omega = sum x_i omega_i`` whose holomorphic ``omega + i *omega``
    has the most uniform conformal factor ``|zeta|^2`` over ``faces``.

    Strip width is inversely proportional to ``|zeta|``, so this is the form whose strips vary
    least in width; its zeros (where strips pinch) are pushed apart rather than crowded.

    Parameters
    ----------
    fg : FormGeometry
    Lam : (k, k) float
        Conjugate matrix.
    P : (k, r) float, optional
        Search only ``x = P y`` (for instance the reflection-symmetric forms of a double cover).
    faces : (f,) int, optional
        Faces over which uniformity is measured (default all).
    rng : numpy.random.Generator, optional
        For the extra random starting points.

    Returns
    -------
    x : (k,) float
        Unit coefficient vector.
    score : float
        :func:`uniformity` of the chosen form (1 is perfectly uniform).
    """
    k = fg.G.shape[2]
    P = np.eye(k) if P is None else P
    faces = np.arange(len(fg.area)) if faces is None else faces
    r = P.shape[1]
    if r > 40:
        # The r^4 tensor would not fit: take the most uniform single basis form.
        scores = []
        for j in range(r):
            scores.append(uniformity(conformal_factor(fg.G[faces], Lam, P[:, j]), fg.area[faces]))
        j = int(np.argmin(scores))
        return P[:, j] / np.linalg.norm(P[:, j]), float(scores[j])
    a_all = fg.area[faces]
    A = a_all.sum()
    # sum_f a (y^T Q_f y)^2 = z^T T z with z = y (x) y and T = sum_f a vec(Q_f) vec(Q_f)^T:
    # matrix products up front (in chunks of faces, to bound memory), then every evaluation
    # costs O(r^4), independent of the mesh.
    T = np.zeros((r * r, r * r))
    Qbar = np.zeros((r, r))
    step = max(1, 2_000_000 // (r * r))
    for lo in range(0, len(faces), step):
        fc = faces[lo:lo + step]
        a = a_all[lo:lo + step]
        Qv = face_quadratics(fg.G[fc], Lam, P).reshape(len(fc), r * r)
        T += Qv.T @ (a[:, None] * Qv)
        Qbar += (a @ Qv).reshape(r, r)

    def objective(y):
        z = np.outer(y, y).reshape(-1)
        W = (T @ z).reshape(r, r)
        s2 = y @ W @ y
        s1 = y @ Qbar @ y
        J = s2 * A / s1 ** 2
        grad = A * (4 * W @ y / s1 ** 2 - 2 * s2 * (2 * Qbar @ y) / s1 ** 3)
        # J is scale-invariant; a soft unit-norm term removes the flat direction for BFGS.
        t = y @ y - 1.0
        return J + t * t, grad + 4 * t * y

    rng = np.random.default_rng(0) if rng is None else rng
    starts = list(np.eye(r)) + list(rng.standard_normal((2, r)))
    best = None
    for y0 in starts:
        res = minimize(objective, y0 / np.linalg.norm(y0), jac=True, method="BFGS",
                       options={"maxiter": 100, "gtol": 1e-6})
        if best is None or res.fun < best.fun:
            best = res
    y = best.x / np.linalg.norm(best.x)
    x = P @ y
    z = np.outer(y, y).reshape(-1)
    score = (z @ T @ z) * A / (y @ Qbar @ y) ** 2
    return x / np.linalg.norm(x), float(score)


def form_zeros(F, me: MeshEdges, omega_real, n=None, cancel_rings=3):
    """Zeros of a holomorphic form from the saddles of its real part (Banchoff's index).

    Around vertex ``v`` the values of the closed real form along the edges ``v -> j`` change sign
    ``2 (k + 1)`` times at a zero of order ``k``; the index ``1 - changes / 2`` sums to the Euler
    characteristic exactly on a closed mesh (one sign change per triangle, at its middle vertex).
    Exact zeros are ordered by vertex index (simulation of simplicity).

    Where negative cotangent weights let the discrete real part have a spurious extremum
    (index +1, impossible for a smooth holomorphic form) it is cancelled against the nearest
    saddle within ``cancel_rings`` rings: such a pair is a discretization artefact.

    Returns
    -------
    vertices : (z,) int
        Vertices with negative index (the zeros).
    multiplicities : (z,) int
        Their orders.
    index : (n,) int
        Index of every vertex after cancellation (zeros negative).
    cancelled : int
        Extremum-saddle pairs cancelled.
    """
    F = np.asarray(F, dtype=np.int64)
    n = int(F.max()) + 1 if n is None else n
    step = me.S * np.asarray(omega_real)[me.FE]  # integral along side k -> k+1

    def sgn(x, a, b):
        s = np.sign(x)
        return np.where(s == 0, np.sign(b - a), s)

    changes = np.zeros(n, dtype=np.int64)
    for k in range(3):
        v = F[:, k]
        j, jj = F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        s1 = sgn(step[:, k], v, j)              # v -> j
        s2 = sgn(-step[:, (k + 2) % 3], v, jj)  # v -> jj
        changes += np.bincount(v, weights=(s1 != s2), minlength=n).astype(np.int64)
    index = 1 - changes // 2
    used = np.zeros(n, bool)
    used[F.reshape(-1)] = True
    index[~used] = 0
    cancelled = 0
    if np.any(index > 0):
        import scipy.sparse as sp

        E = me.E
        A = sp.coo_matrix((np.ones(2 * len(E)), (E.reshape(-1), E[:, ::-1].reshape(-1))), shape=(n, n)).tocsr()
        for p in np.flatnonzero(index > 0):
            while index[p] > 0:
                x = np.zeros(n)
                x[p] = 1.0
                hit = None
                for _ in range(cancel_rings):
                    x = A @ x + x
                    cand = np.flatnonzero((x > 0) & (index < 0))
                    if len(cand):
                        hit = cand[0]
                        break
                if hit is None:
                    break
                index[hit] += 1
                index[p] -= 1
                cancelled += 1
    zv = np.flatnonzero(index < 0)
    return zv, -index[zv], index, cancelled
