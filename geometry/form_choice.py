"""The holomorphic 1-form of a higher-genus surface whose strips have the most even widths.

On a closed surface of genus ``g`` the holomorphic 1-forms are a ``g``-dimensional complex space;
the conformal map by ``zeta`` cuts strips whose physical width at a point is the conformal
spacing divided by ``|zeta|`` there (``|zeta|`` measured in the surface metric, one value per
face). Multiplying ``zeta`` by a complex number rotates and scales the whole image and changes no
width ratio, so the choice is a point of ``CP^(g-1)`` (for ``g = 2`` two real parameters). This
module picks the point that minimises a robust spread of ``log |zeta|``: the area-weighted 5 to 95
percentile range, which is the log of the ratio of the widest to the narrowest strip width over
90% of the surface (the zeros, where every form vanishes, fall in the clipped tails).

The forms are given as in :mod:`geometry.holomorphic`: real harmonic forms ``x`` (coefficients on a
harmonic basis with per-face gradients ``G``) and the conjugate matrix ``Lambda``, so that
``zeta(x) = omega(x) + i *omega(x)`` with ``*omega(x) = omega(Lambda x)``. Multiplying by ``i``
maps ``x`` to ``J x = -Lambda x``.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from .holomorphic import conformal_factor, face_quadratics

__all__ = ["FormChoice", "complex_basis", "log_modulus_spread", "choose_even_form"]

PERCENTILES = (5.0, 95.0)


class FormChoice:
    """The result of :func:`choose_even_form`.

    Attributes
    ----------
    x : (2g,) float
        Unit real coefficient vector of the chosen form on the harmonic basis.
    coefficients : (g,) complex
        The chosen form in the complex basis ``zeta(b_1), ..., zeta(b_g)`` of
        :func:`complex_basis` (``b_1`` is the starting form), normalised to unit length with
        the largest entry real and positive.
    spread : float
        :func:`log_modulus_spread` of the chosen form over all faces.
    spread_start : float
        The same of the starting form (never less than ``spread``).
    evaluations : int
        Objective evaluations of the search (coarse grid and refinement).
    """

    def __init__(self, x, coefficients, spread, spread_start, evaluations):
        self.x, self.coefficients = x, coefficients
        self.spread, self.spread_start, self.evaluations = spread, spread_start, evaluations

    def as_info(self) -> dict:
        """JSON-able summary: spreads as log ranges and as width ratios, and the coefficients."""
        lo, hi = PERCENTILES
        return {"objective": f"area-weighted {lo:g}-{hi:g} percentile range of log|zeta| over the faces",
                "log_spread": {"before": self.spread_start, "after": self.spread},
                # widest / narrowest local strip width over the middle 90% of the area
                "width_ratio": {"before": float(np.exp(self.spread_start)), "after": float(np.exp(self.spread))},
                "coefficients": [[float(c.real), float(c.imag)] for c in self.coefficients],
                "coefficients_note": "complex coefficients on zeta(b_1) .. zeta(b_g), b_1 the most uniform "
                                     "|zeta|^2 form (the 'before'), the others completing a complex basis",
                "harmonic_coefficients": [float(v) for v in self.x],
                "evaluations": int(self.evaluations)}


def complex_basis(Lam, x0):
    """Real vectors ``B = [b_1, J b_1, ..., b_g, J b_g]`` with ``b_1 = x0`` spanning ``R^(2g)``.

    Parameters
    ----------
    Lam : (2g, 2g) float
        Conjugate matrix (``Lam @ Lam`` close to ``-I``).
    x0 : (2g,) float
        The first basis form.

    Returns
    -------
    B : (2g, 2g) float
        Columns ``2j`` and ``2j + 1`` are ``b_j`` and ``J b_j = -Lam b_j``, so that the real form
        of ``sum_j c_j zeta(b_j)`` is ``B @ [Re c_1, Im c_1, ..., Re c_g, Im c_g]``.
    """
    k = len(x0)
    J = -np.asarray(Lam, float)
    cols = []
    ortho = np.zeros((k, 0))

    def add(b):
        nonlocal ortho
        b = b / np.linalg.norm(b)
        cols.extend([b, J @ b])
        for v in (b, J @ b):
            v = v - ortho @ (ortho.T @ v)
            ortho = np.column_stack([ortho, v / np.linalg.norm(v)])

    add(np.asarray(x0, float))
    while len(cols) < k:
        # the standard basis vector farthest from the span so far (deterministic)
        R = np.eye(k) - ortho @ ortho.T
        add(R[:, int(np.argmax(np.linalg.norm(R, axis=0)))])
    return np.column_stack(cols)


def _spread(q, area, total):
    """Area-weighted percentile range of ``0.5 log q``."""
    lq = 0.5 * np.log(np.maximum(q, 1e-300))
    order = np.argsort(lq)
    c = np.cumsum(area[order])
    lo, hi = PERCENTILES
    i = np.searchsorted(c, lo / 100 * total)
    j = np.searchsorted(c, hi / 100 * total)
    return float(lq[order[min(j, len(c) - 1)]] - lq[order[min(i, len(c) - 1)]])


def log_modulus_spread(G, Lam, area, x) -> float:
    """Area-weighted 5-95 percentile range of ``log |zeta|`` for the real form ``x``.

    Parameters
    ----------
    G : (m, 3, 2g) float
        Per-face gradients of the harmonic basis.
    Lam : (2g, 2g) float
        Conjugate matrix.
    area : (m,) float
        Face areas.
    x : (2g,) float
        Real coefficients of the form.

    Returns
    -------
    float
        ``log(w_95 / w_5)`` of the local strip width ``w ~ 1 / |zeta|`` (0 when even).
    """
    return _spread(conformal_factor(G, Lam, x), np.asarray(area, float), float(np.sum(area)))


def _coarse_points(g, n_alpha=7, n_beta=12, n_random=48):
    """Coarse points of ``CP^(g-1)`` as unit complex vectors ``(g,)``, deterministic.

    ``g = 2``: ``(cos a, sin a e^(i b))`` on a grid of ``a`` in ``[0, pi/2]`` and ``b`` in
    ``[0, 2 pi)``. Larger ``g``: the basis points, the pairs ``(e_1 + e^(i b) e_j) / sqrt 2`` and
    seeded random points.
    """
    pts = [np.eye(g, dtype=complex)[0]]
    if g == 1:
        return pts
    if g == 2:
        for a in np.linspace(0, np.pi / 2, n_alpha)[1:]:
            betas = [0.0] if a == np.pi / 2 else np.arange(n_beta) * 2 * np.pi / n_beta
            for b in betas:
                pts.append(np.array([np.cos(a), np.sin(a) * np.exp(1j * b)]))
        return pts
    for j in range(1, g):
        pts.append(np.eye(g, dtype=complex)[j])
        for b in np.arange(4) * np.pi / 2:
            c = np.zeros(g, complex)
            c[0], c[j] = 1, np.exp(1j * b)
            pts.append(c / np.sqrt(2))
    rng = np.random.default_rng(0)
    for _ in range(n_random):
        c = rng.standard_normal(g) + 1j * rng.standard_normal(g)
        pts.append(c / np.linalg.norm(c))
    return pts


def _real(c):
    return np.column_stack([c.real, c.imag]).reshape(-1)


def choose_even_form(G, Lam, area, x0, *, sample: int = 6000, refine_faces: int = 24000,
                     maxiter: int = 200) -> FormChoice:
    """The holomorphic form of the most even strip widths, searched over ``CP^(g-1)``.

    A coarse deterministic grid (:func:`_coarse_points`) is scored on a strided sample of the
    faces; the best point is refined by Nelder-Mead in the affine chart where its largest
    complex coefficient is 1 (``2g - 2`` real parameters) on a larger sample; the result is
    scored on all faces and kept only if it beats the starting form there, so the returned
    spread never exceeds the starting form's.

    Parameters
    ----------
    G : (m, 3, 2g) float
        Per-face gradients of the harmonic basis.
    Lam : (2g, 2g) float
        Conjugate matrix.
    area : (m,) float
        Face areas.
    x0 : (2g,) float
        The starting form (part of the search space: the grid's first point).
    sample, refine_faces : int
        Faces scored on the coarse grid and in the refinement (every k-th face).
    maxiter : int
        Nelder-Mead iterations.

    Returns
    -------
    FormChoice
    """
    G = np.asarray(G, float)
    area = np.asarray(area, float)
    k = G.shape[2]
    if k % 2 or k < 2:
        raise ValueError(f"need an even number (2g >= 2) of harmonic forms, got {k}")
    g = k // 2
    x0 = np.asarray(x0, float) / np.linalg.norm(x0)
    B = complex_basis(Lam, x0)
    m = len(area)
    total = float(area.sum())

    def subset(n):
        idx = np.arange(0, m, max(1, m // n))
        return face_quadratics(G[idx], Lam, B), area[idx], float(area[idx].sum())

    evals = 0

    def score(Q, a, tot, c):
        nonlocal evals
        evals += 1
        r = _real(c)
        return _spread(np.einsum("fij,i,j->f", Q, r, r), a, tot)

    Qs = subset(sample)
    pts = _coarse_points(g)
    vals = [score(*Qs, c) for c in pts]
    best = pts[int(np.argmin(vals))]
    if g > 1:
        Qr = subset(refine_faces)
        p = int(np.argmax(np.abs(best)))
        free = [j for j in range(g) if j != p]

        def chart(y):
            c = np.zeros(g, complex)
            c[p] = 1.0
            c[free] = y[0::2] + 1j * y[1::2]
            return c

        b = best / best[p]
        y0 = _real(b[free])
        res = minimize(lambda y: score(*Qr, chart(y)), y0, method="Nelder-Mead",
                       options={"maxiter": maxiter, "xatol": 1e-3, "fatol": 1e-5,
                                "initial_simplex": y0 + np.vstack([np.zeros(len(y0)), 0.15 * np.eye(len(y0))])})
        best = chart(res.x)
    Qa = face_quadratics(G, Lam, B)
    s_best = score(Qa, area, total, best)
    s0 = score(Qa, area, total, np.eye(g, dtype=complex)[0])
    if not s_best < s0:
        best, s_best = np.eye(g, dtype=complex)[0], s0
    c = best / np.linalg.norm(best)
    c = c * np.exp(-1j * np.angle(c[int(np.argmax(np.abs(c)))]))
    x = B @ _real(c)
    return FormChoice(x / np.linalg.norm(x), c, s_best, s0, evals)
