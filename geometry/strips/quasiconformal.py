"""An area-evening quasi-conformal change of the strip coordinates, its crossing angle bounded.

A conformal map scales lengths by one factor in every direction, so the strips between evenly
placed cut lines are as uneven as the factor: narrow on the Kitten's handle, wide on its body.
Placing the cut lines (:mod:`geometry.strips`) evens the strips' *mean* widths only: a leaf runs
through narrow and wide parts alike. Here a family's coordinate is reparametrised column by column
instead: along each leaf of the other family (``s = const`` for the h family) ``t`` is replaced by
the physical width accumulated from the family's first line, normalised, so evenly spaced levels of
the new coordinate are evenly wide strips in every column. The new cut lines are no longer leaves
of the horizontal foliation: they tilt against the other family's leaves, and the map becomes
quasi-conformal. The change is blended in, ``t' = (1 - a) t + a W(s, t)``, with the largest ``a``
that keeps the crossing angle within ``90 +- max_angle`` degrees (on 99% of the surface: the
discrete conformal map itself already deviates by a few degrees on a scan's noisy faces).
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["even_area_coordinates", "crossing_angles", "EVEN_WIDTHS_MAX_ANGLE_DEG"]

# With the paper's minimum width and even widths (the station's default), the coordinates are made
# quasi-conformal within 90 +- this many degrees first: measured at 24 strips per family and
# 200 mm, it takes the Kitten's spread from 3.31 / 2.68 to 2.51 / 2.20 and the quads from 1.30%
# to 1.03% of the diagonal, leaves the Bimba as it was, and the dumbbell's v strips 2.27 -> 1.79.
EVEN_WIDTHS_MAX_ANGLE_DEG = 15.0


def _face_gradients(V, F, x):
    """3D gradients of the per-corner function ``x (m, 3)`` on each face, ``(m, 3)``."""
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    d1, d2 = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]
    g11, g12, g22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    det = np.maximum(g11 * g22 - g12 ** 2, 1e-300)
    a = (g22 * d1 - g12 * d2) / det
    b = (g11 * d2 - g12 * d1) / det
    return a[:, None] * e1 + b[:, None] * e2


def crossing_angles(V, F, st):
    """Angle between the two families' leaves on every face, in degrees (90: orthogonal).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    st : (m, 3, 2) float
        Strip coordinates of the face corners.

    Returns
    -------
    angle : (m,) float
        The angle between the gradients of ``s`` and ``t`` (that of their level lines), in
        ``[0, 180]``.
    """
    return _angles(_metric(V, F), st)


def _metric(V, F):
    """Each face's first fundamental form in its edges ``e1 = v1 - v0``, ``e2 = v2 - v0``:
    ``(g11, g12, g22, det)``, each ``(m,)``."""
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    g11, g12, g22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    return g11, g12, g22, np.maximum(g11 * g22 - g12 ** 2, 1e-300)


def _angles(metric, st):
    """:func:`crossing_angles` from the faces' metric (:func:`_metric`): the gradients are
    ``a e1 + b e2``, and their dot products need only the metric, not the 3D edges."""
    g11, g12, g22, det = metric

    def coefficients(x):
        d1, d2 = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]
        return (g22 * d1 - g12 * d2) / det, (g11 * d2 - g12 * d1) / det

    a_s, b_s = coefficients(st[:, :, 0])
    a_t, b_t = coefficients(st[:, :, 1])
    dot = a_s * a_t * g11 + (a_s * b_t + b_s * a_t) * g12 + b_s * b_t * g22
    n_s = np.sqrt(np.maximum(a_s * a_s * g11 + 2 * a_s * b_s * g12 + b_s * b_s * g22, 0.0))
    n_t = np.sqrt(np.maximum(a_t * a_t * g11 + 2 * a_t * b_t * g12 + b_t * b_t * g22, 0.0))
    c = dot / np.maximum(n_s * n_t, 1e-300)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _width_map(V, F, st, frame, axis, cols, bins, smooth):
    """Normalised accumulated width ``W (cols, bins + 1)`` of one family over a grid of the two
    coordinates: ``W[c, b]`` at the other coordinate's column ``c`` and the family's level ``b``."""
    lo, hi = frame.t_range if axis == 1 else frame.s_range
    olo, ohi = frame.s_range if axis == 1 else frame.t_range
    per = frame.periodic_t if axis == 1 else frame.periodic_s
    oper = frame.periodic_s if axis == 1 else frame.periodic_t
    x = st[:, :, axis].mean(axis=1)
    o = st[:, :, 1 - axis].mean(axis=1)
    if per:
        x = np.mod(x - lo, hi - lo) + lo
    if oper:
        o = np.mod(o - olo, ohi - olo) + olo
    # Physical width per unit of the family's coordinate on each face: 1 / |grad x|.
    g = np.linalg.norm(_face_gradients(V, F, st[:, :, axis]), axis=1)
    w = 1.0 / np.maximum(g, 1e-300)
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    ib = np.clip(((x - lo) / (hi - lo) * bins).astype(np.int64), 0, bins - 1)
    ic = np.clip(((o - olo) / (ohi - olo) * cols).astype(np.int64), 0, cols - 1)
    key = ic * bins + ib
    # Area-weighted mean width in each cell of the grid.
    num = np.bincount(key, area * w, cols * bins).reshape(cols, bins)
    den = np.bincount(key, area, cols * bins).reshape(cols, bins)
    M = np.full((cols, bins), np.nan)
    ok = den > 0
    M[ok] = num[ok] / den[ok]
    centers = np.arange(bins) + 0.5
    for c in range(cols):  # empty cells take their column's neighbours (a boundary's shape)
        good = ok[c]
        if good.any():
            M[c] = np.interp(centers, centers[good], M[c][good], period=bins if per else None)
    empty = ~np.isfinite(M).all(axis=1)
    if empty.all():
        raise InputError("the strip coordinates have no area to even out")
    M[empty] = np.nanmean(M[~empty], axis=0)
    # Smoothed across the columns (periodic if the other family closes): the new lines' slopes.
    if smooth > 0:
        k = np.exp(-0.5 * (np.arange(-3 * smooth, 3 * smooth + 1) / smooth) ** 2)
        k /= k.sum()
        pad = len(k) // 2
        Mp = np.concatenate([M[-pad:], M, M[:pad]]) if oper else np.concatenate([M[:1].repeat(pad, 0), M,
                                                                                 M[-1:].repeat(pad, 0)])
        M = np.stack([np.convolve(Mp[:, b], k, mode="valid") for b in range(bins)], axis=1)
    W = np.concatenate([np.zeros((cols, 1)), np.cumsum(M, axis=1)], axis=1)
    return W / W[:, -1:]


def _apply(st, frame, axis, W, a):
    """The blended coordinate ``(1 - a) x + a W(o, x)`` at every corner (bilinear in the grid)."""
    lo, hi = frame.t_range if axis == 1 else frame.s_range
    olo, ohi = frame.s_range if axis == 1 else frame.t_range
    per = frame.periodic_t if axis == 1 else frame.periodic_s
    oper = frame.periodic_s if axis == 1 else frame.periodic_t
    cols, nb = W.shape[0], W.shape[1] - 1
    x = st[:, :, axis]
    o = st[:, :, 1 - axis]
    turns = np.floor((x - lo) / (hi - lo)) if per else np.zeros_like(x)
    u = ((x - lo) / (hi - lo) - turns) * nb
    u = np.clip(u, 0, nb)
    v = (o - olo) / (ohi - olo) * cols - 0.5
    v = np.mod(v, cols) if oper else np.clip(v, 0, cols - 1)
    c0 = np.floor(v).astype(np.int64)
    fc = v - c0
    c1 = (c0 + 1) % cols if oper else np.minimum(c0 + 1, cols - 1)
    c0 = c0 % cols
    b0 = np.clip(np.floor(u).astype(np.int64), 0, nb - 1)
    fb = u - b0

    def at(c):
        return W[c, b0] * (1 - fb) + W[c, b0 + 1] * fb

    Wv = at(c0) * (1 - fc) + at(c1) * fc  # in [0, 1]
    new = lo + (hi - lo) * (turns + Wv)
    out = st.copy()
    out[:, :, axis] = (1 - a) * x + a * new
    return out


def even_area_coordinates(V, F, st, frame, *, max_angle: float = 15.0, families=("h", "v"), cols: int = 48,
                          bins: int = 96, smooth: float = 2.0, quantile: float = 99.0):
    """Strip coordinates reparametrised for even widths along the leaves, within an angle bound.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    st : (m, 3, 2) float
        The conformal strip coordinates (:func:`geometry.strips.frame.st_coordinates`).
    frame : StripFrame
    max_angle : float
        Degrees: the leaves of the two families cross at ``90 +- max_angle`` on ``quantile``
        percent of the surface's area.
    families : tuple of str
        Which families' coordinates to even (``"h"``: ``t``, ``"v"``: ``s``).
    cols, bins : int
        The grid the widths are accumulated on.
    smooth : float
        Gaussian smoothing across columns, in columns.
    quantile : float

    Returns
    -------
    st : (m, 3, 2) float
        New coordinates (a copy); the periods and ranges of the frame are kept.
    info : dict
        ``blend`` (the ``a`` used, 0: conformal), ``angle_deviation_deg`` (the quantile and the
        greatest deviation from 90 degrees, before and after).
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    st = np.asarray(st, float)
    metric = _metric(V, F)
    area = 0.5 * np.sqrt(metric[3])

    def deviation(x):
        d = np.abs(_angles(metric, x) - 90.0)
        d = np.where(np.isfinite(d), d, 0.0)
        idx = np.argsort(d)
        cum = np.cumsum(area[idx]) / area.sum()
        return float(d[idx][np.searchsorted(cum, quantile / 100.0)]), float(d.max())

    maps = [(1 if f == "h" else 0, _width_map(V, F, st, frame, 1 if f == "h" else 0, cols, bins, smooth))
            for f in families]

    def blended(a):
        x = st
        for axis, W in maps:
            x = _apply(x, frame, axis, W, a)
        return x

    base = deviation(st)
    lo_a, hi_a = 0.0, 1.0
    if deviation(blended(1.0))[0] <= max_angle:
        lo_a = 1.0
    else:
        for _ in range(12):  # bisection on the blend: the deviation grows with it
            mid = 0.5 * (lo_a + hi_a)
            if deviation(blended(mid))[0] <= max_angle:
                lo_a = mid
            else:
                hi_a = mid
    out = blended(lo_a)
    after = deviation(out)
    return out, {"blend": round(lo_a, 4), "max_angle_deg": max_angle, "quantile": quantile,
                 "angle_deviation_deg": {"conformal": {"q": round(base[0], 2), "max": round(base[1], 2)},
                                         "used": {"q": round(after[0], 2), "max": round(after[1], 2)}}}
