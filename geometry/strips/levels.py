"""Where the cut lines of a strip family go: even mean widths, narrowed where the surface bends.

Level spacing: equal conformal steps give strips of unequal physical width, because a conformal map
scales lengths by its conformal factor ``exp(lambda)``. :func:`place_levels` spaces the cut lines by the
*mean physical width* of the band between them instead: the density ``w(t) = (area of the band at t)
/ (length of its leaf * dt)`` is integrated across the family and split into equal parts.

Even widths are not always possible: a strip is a chain of flat quads spanning its width, so where
the surface bends across it (the tip of a nose, a neck) a strip of width ``w`` stands ``k w**2 / 8``
off the surface. :func:`sag_density` gives the density of cut lines that keeps every strip within a
tolerance, and :func:`capped_density` the mean-width density raised to it where it is needed: even
widths wherever the surface allows them, narrower strips where it bends.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from .frame import StripFrame

__all__ = ["width_density", "place_levels", "estimated_widths", "face_areas", "face_curvature",
           "shape_operator", "across_curvature", "sag_density", "capped_density", "midpoints", "refine_levels"]


_last_areas = [None, None, None]  # the last mesh's (V, F, areas): one build asks for them ~30 times


def face_areas(V, F):
    """Triangle areas, ``(m,)``; the last mesh's are kept (the same arrays, never changed here)."""
    if _last_areas[0] is V and _last_areas[1] is F:
        return _last_areas[2]
    A = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    A.flags.writeable = False
    _last_areas[:] = [V, F, A]
    return A


def width_density(V, F, st, frame: StripFrame, axis: int, bins: int = 256, power: float = 1.0,
                  skip: float = 0.0):
    """Mean physical width per unit of one strip coordinate, as a histogram.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    st : (m, 3, 2) float
        From :func:`geometry.strips.frame.st_coordinates`.
    frame : StripFrame
    axis : int
        1 for the h family (its strips lie between levels of ``t``), 0 for the v family (``s``).
    bins : int
    power : float
        Which mean of the width along each leaf to use: 1, the length-weighted mean (area /
        length); larger values weigh the widest parts more (``inf``: the widest point).
    skip : float
        With ``power=inf``: the widest point once this share of each leaf's length, its widest
        parts, is left out (a weighted quantile of the faces' widths along the leaf). A face of
        a scan folded or crushed in the conformal image (the Bimba's ear holds five with 10**4
        times the median conformal factor, and almost no area) has no width of its own; the
        plain maximum would take it for the widest band of the surface.

    Returns
    -------
    edges : (bins + 1,) float
        Bin edges over the coordinate's range (one period if periodic).
    w : (bins,) float
        Physical width of a band of unit coordinate height, averaged along the band (length units
        of ``V``): band area / (leaf length * coordinate height).
    """
    periodic = frame.periodic_t if axis == 1 else frame.periodic_s
    lo, hi = frame.t_range if axis == 1 else frame.s_range
    along = frame.e1 if axis == 1 else frame.e2
    det = abs((np.conj(frame.e1) * frame.e2).imag)
    x = st[:, :, 0], st[:, :, 1]
    ds1 = x[0][:, 1] - x[0][:, 0]
    dt1 = x[1][:, 1] - x[1][:, 0]
    ds2 = x[0][:, 2] - x[0][:, 0]
    dt2 = x[1][:, 2] - x[1][:, 0]
    area_st = 0.5 * np.abs(ds1 * dt2 - ds2 * dt1)
    area3 = face_areas(V, F)
    # Conformal factor exp(lambda) of each face: physical length / conformal length.
    scale = np.sqrt(area3 / np.maximum(area_st * det, 1e-300))
    leaf = area_st * abs(along) * scale  # leaf length times coordinate height, per face
    c = st[:, :, axis].mean(axis=1)
    if periodic:
        c = np.mod(c - lo, hi - lo) + lo
    edges = np.linspace(lo, hi, bins + 1)
    idx = np.clip(((c - lo) / (hi - lo) * bins).astype(np.int64), 0, bins - 1)
    L = np.bincount(idx, leaf, bins)
    ok = L > 0
    if not ok.any():
        raise InputError("the conformal map has no area: all faces are degenerate in the conformal image")
    wf = scale * det / abs(along)  # each face's physical width per unit of the coordinate
    if np.isinf(power) and skip > 0:
        # Faces in order of bin, then width; per bin the first face where the leaf length so far
        # reaches (1 - skip) of the bin's: all but the widest ``skip`` of the leaf is no wider.
        order = np.lexsort((wf, idx))
        run = np.cumsum(leaf[order])
        before = np.concatenate([[0.0], np.cumsum(L)])[:-1]
        at = np.searchsorted(run, before + (1.0 - skip) * L, side="left")
        # Within the bin's own faces, whatever the rounding of the running sum.
        first = np.searchsorted(idx[order], np.arange(bins), side="left")
        last = np.searchsorted(idx[order], np.arange(bins), side="right") - 1
        at = np.minimum(np.clip(at, first, np.maximum(last, first)), len(order) - 1)  # (empty bins: not ok)
        M = np.where(ok, wf[order][at], 0.0)
    elif np.isinf(power):
        M = np.zeros(bins)
        np.maximum.at(M, idx, wf)
    else:
        # Normalised to the largest width so high powers stay finite.
        top = float(wf.max()) if wf.max() > 0 else 1.0
        M = (np.bincount(idx, leaf * (wf / top) ** power, bins) / np.maximum(L, 1e-300)) ** (1.0 / power) * top
    centers = 0.5 * (edges[1:] + edges[:-1])
    w = np.interp(centers, centers[ok], M[ok])  # empty bins take their neighbours' width
    return edges, w


def along_leaf_variation(V, F, st, frame: StripFrame, bins: int = 128, q: float = 0.9):
    """How much the strips' width varies along their leaves under the map, per family.

    For each band of a family's coordinate, the widest point along the leaf over the mean width
    along it (:func:`width_density`, the widest thousandth of each leaf left out); the ``q``
    quantile of that ratio over the family's area. 1 where every leaf is as wide everywhere (the
    circles of a flat annulus), large where a leaf runs from a wide body into a thin handle.

    Returns
    -------
    variation : dict
        ``{"h": float, "v": float}``.
    """
    out = {}
    for fam, axis in (("h", 1), ("v", 0)):
        edges, mean = width_density(V, F, st, frame, axis, bins)
        _, widest = width_density(V, F, st, frame, axis, bins, power=np.inf, skip=1e-3)
        ratio = widest / np.maximum(mean, 1e-300)
        weight = mean * np.diff(edges)  # the bands' areas per unit leaf length
        order = np.argsort(ratio)
        cum = np.cumsum(weight[order]) / max(float(weight.sum()), 1e-300)
        out[fam] = float(ratio[order][min(int(np.searchsorted(cum, q)), len(ratio) - 1)])
    return out


def place_levels(lo: float, hi: float, n: int, periodic: bool, edges=None, w=None):
    """Positions of the cut lines of one family.

    Parameters
    ----------
    lo, hi : float
        The coordinate's range (one period if ``periodic``).
    n : int
        Number of strips.
    periodic : bool
        Closed strips: ``n`` cut lines in ``[lo, hi)``, the first at ``lo``; otherwise ``n + 1``
        lines from ``lo`` to ``hi`` (the outermost on the boundary).
    edges, w : arrays, optional
        Width density from :func:`width_density`. Without it, the levels are evenly spaced in the
        conformal coordinate (the paper's slicing).

    Returns
    -------
    levels : (n,) or (n + 1,) float, increasing
    """
    if n < 1:
        raise InputError(f"the number of strips must be at least 1, got {n}")
    k = np.arange(n + 1) / n
    if w is None:
        levels = lo + (hi - lo) * k
    else:
        W = np.concatenate([[0.0], np.cumsum(w * np.diff(edges))])
        levels = np.interp(k * W[-1], W, edges)
        levels[0], levels[-1] = lo, hi
    if periodic:
        levels = levels[:-1]
    return levels


def estimated_widths(levels, periodic: bool, period: float, edges, w):
    """Mean physical width of each strip between consecutive levels, from the width density.

    Returns
    -------
    widths : (n,) float
    """
    W = np.concatenate([[0.0], np.cumsum(w * np.diff(edges))])
    lo = edges[0]

    def cum(x):
        x = np.asarray(x, float)
        if periodic:
            turns = np.floor((x - lo) / period)
            return turns * W[-1] + np.interp(x - turns * period, edges, W)
        return np.interp(x, edges, W)

    lv = np.asarray(levels, float)
    if periodic:
        lv = np.concatenate([lv, [lv[0] + period]])
    return np.diff(cum(lv))


def face_curvature(V, F):
    """A smooth estimate of the largest normal curvature at each face, ``(m,)`` (1 / length).

    The change of the vertex normals along each edge over its length, the largest of the three
    edges, averaged over the neighbouring faces twice (one noisy triangle of a scan should not
    decide where the cut lines go).
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    fi = F.ravel()
    vn = np.stack([np.bincount(fi, np.repeat(fn[:, d], 3), minlength=len(V)) for d in range(3)], axis=1)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
    k = np.zeros(len(F))
    for a, b in ((0, 1), (1, 2), (2, 0)):
        dn = np.linalg.norm(vn[F[:, a]] - vn[F[:, b]], axis=1)
        dx = np.linalg.norm(V[F[:, a]] - V[F[:, b]], axis=1)
        k = np.maximum(k, dn / np.maximum(dx, 1e-300))
    count = np.bincount(F.ravel(), minlength=len(V)).astype(float)
    for _ in range(2):
        kv = np.bincount(F.ravel(), np.repeat(k, 3), minlength=len(V)) / np.maximum(count, 1)
        k = kv[F].mean(axis=1)
    return k


def _vertex_normals(V, F):
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    fi = F.ravel()
    vn = np.stack([np.bincount(fi, np.repeat(fn[:, d], 3), minlength=len(V)) for d in range(3)], axis=1)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


def shape_operator(V, F, smooth: int = 2):
    """The shape operator of each face as a 3D tensor, ``(m, 3, 3)`` (1 / length).

    Fitted (least squares, symmetric) to the change of the area-weighted vertex normals along the
    face's three edges, then averaged over the neighbouring faces ``smooth`` times: averaging the
    tensor cancels the noise of a jittered or scanned mesh, where averaging ``|k|`` would only
    accumulate it. ``u @ S @ u`` is the normal curvature in the unit tangent direction ``u``.
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    vn = _vertex_normals(V, F)
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    n = np.cross(e1, e2)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    t1 = e1 / np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-300)
    t2 = np.cross(n, t1)
    sxx = sxy = syy = sxp = syp = sxq = syq = 0.0
    for i, j in ((0, 1), (1, 2), (2, 0)):
        E = V[F[:, j]] - V[F[:, i]]
        D = vn[F[:, j]] - vn[F[:, i]]
        x, y = (E * t1).sum(1), (E * t2).sum(1)
        p, q = (D * t1).sum(1), (D * t2).sum(1)
        sxx, sxy, syy = sxx + x * x, sxy + x * y, syy + y * y
        sxp, syp, sxq, syq = sxp + x * p, syp + y * p, sxq + x * q, syq + y * q
    # Normal equations of S (x, y) = (p, q), S = [[s11, s12], [s12, s22]], over the three edges.
    A = np.zeros((len(F), 3, 3))
    A[:, 0, 0], A[:, 0, 1], A[:, 1, 0] = sxx, sxy, sxy
    A[:, 1, 1], A[:, 1, 2], A[:, 2, 1], A[:, 2, 2] = sxx + syy, sxy, sxy, syy
    A += 1e-12 * (sxx + syy)[:, None, None] * np.eye(3)
    rhs = np.stack([sxp, syp + sxq, syq], axis=1)
    s11, s12, s22 = np.linalg.solve(A, rhs[:, :, None])[:, :, 0].T
    B = np.stack([t1, t2], axis=1)  # (m, 2, 3)
    S2 = np.stack([np.stack([s11, s12], 1), np.stack([s12, s22], 1)], 1)
    S = np.matmul(np.matmul(B.transpose(0, 2, 1), S2), B).reshape(-1, 9)
    count = np.maximum(np.bincount(F.ravel(), minlength=len(V)).astype(float), 1)
    for _ in range(smooth):
        Sv = np.stack([np.bincount(F.ravel(), np.repeat(S[:, d], 3), minlength=len(V)) for d in range(9)], 1)
        S = (Sv / count[:, None])[F].mean(axis=1)
    return S.reshape(-1, 3, 3)


def across_curvature(V, F, st, axis: int, smooth: int = 2, S=None):
    """Normal curvature across one family's leaves and the gradient of its coordinate, per face.

    A strip is a chain of flat quads spanning its width, so it can follow the surface along its
    length but not across it: where the surface bends across the strip by the normal curvature
    ``k`` in that direction, a strip of physical width ``w`` stands ``k w**2 / 8`` off it.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    st : (m, 3, 2) float
        From :func:`geometry.strips.frame.st_coordinates`.
    axis : int
        1 for the h family (across its leaves is the gradient of ``t``), 0 for the v family.
    smooth : int
        Passes of averaging (see :func:`shape_operator`).
    S : (m, 3, 3) float, optional
        :func:`shape_operator` of the mesh, if already computed (then ``smooth`` is not used).

    Returns
    -------
    k : (m,) float
        ``|II(u, u)|`` for ``u`` the unit gradient of the coordinate (1 / length).
    grad : (m,) float
        ``|grad coordinate|`` (coordinate units per length): a band of coordinate height ``dt`` is
        ``dt / grad`` wide.
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    c = st[:, :, axis]
    d1, d2 = c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]
    g11, g12, g22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    det = np.maximum(g11 * g22 - g12 ** 2, 1e-300)
    a = (g22 * d1 - g12 * d2) / det
    b = (g11 * d2 - g12 * d1) / det
    g = a[:, None] * e1 + b[:, None] * e2
    grad = np.linalg.norm(g, axis=1)
    u = g / np.maximum(grad, 1e-300)[:, None]
    if S is None:
        S = shape_operator(V, F, smooth)
    k = np.abs((np.matmul(S, u[:, :, None])[:, :, 0] * u).sum(axis=1))
    return k, grad


def sag_density(V, F, st, frame: StripFrame, axis: int, tol: float, bins: int = 256, S=None):
    """Strips per unit of one coordinate needed so no strip stands more than ``tol`` off the surface.

    A strip between levels ``t`` and ``t + dt`` is ``dt / grad`` wide; across it the surface bends
    by ``k`` (:func:`across_curvature`), so its quads sag by ``k dt**2 / (8 grad**2)``. The band
    at ``t`` needs ``dt <= sqrt(8 tol / M(t))`` with ``M(t)`` the largest ``k / grad**2`` along its
    leaf: a density of ``sqrt(M / (8 tol))`` strips per unit. It is widened by a running maximum
    over half a strip, since a strip takes the worst of the band it spans.

    ``S``: :func:`shape_operator` of the mesh, if already computed.

    Returns
    -------
    edges : (bins + 1,) float
    rho : (bins,) float
        Strips per unit coordinate; its integral is the fewest strips that keep the sag within
        ``tol`` (estimated).
    """
    periodic = frame.periodic_t if axis == 1 else frame.periodic_s
    lo, hi = frame.t_range if axis == 1 else frame.s_range
    k, grad = across_curvature(V, F, st, axis, S=S)
    c = st[:, :, axis].mean(axis=1)
    if periodic:
        c = np.mod(c - lo, hi - lo) + lo
    idx = np.clip(((c - lo) / (hi - lo) * bins).astype(np.int64), 0, bins - 1)
    M = np.zeros(bins)
    np.maximum.at(M, idx, k / np.maximum(grad, 1e-300) ** 2)
    rho = np.sqrt(M / (8.0 * tol))
    # A strip spans 1 / rho; spread each bin's need over half that on either side.
    reach = np.ceil(0.5 * bins / np.maximum(rho * (hi - lo), 1e-300))
    i = np.arange(bins)
    dist = np.abs(i[:, None] - i[None, :])
    if periodic:
        dist = np.minimum(dist, bins - dist)
    out = np.where(dist <= reach[:, None], rho[:, None], 0.0).max(axis=0)
    return np.linspace(lo, hi, bins + 1), out


def capped_density(n: int, edges, w, rho, reach: float = 0.8):
    """The level density that evens out mean widths where the sag allows it.

    ``max(c * w, rho)`` with ``c`` chosen so the density integrates to ``n`` strips: strips keep even
    mean widths (density proportional to the width density ``w``, as :func:`place_levels` uses it)
    except where the surface bends so much across them that they must be narrower (``rho``, from
    :func:`sag_density`). When ``rho`` alone needs more than ``n`` strips, the tolerance
    cannot be met: ``rho`` is scaled down to need ``reach * n`` (a tolerance larger by
    ``(needed / (reach n))**2``), so the worst bands are narrowed most and the rest keeps even widths.

    Returns
    -------
    density : (bins,) float
    needed : float
        The integral of ``rho`` as given: the fewest strips that keep the sag within its tolerance.
    capped : float
        Fraction of the coordinate's range where ``rho`` decides.
    """
    dx = np.diff(edges)
    needed = float(np.sum(rho * dx))
    if needed > n:
        # The tolerance cannot be met: relax it (rho scales as 1 / sqrt(tolerance)) until the
        # narrowed strips take ``reach`` of the count, so the sag still goes where it is worst
        # without starving the rest of the surface.
        rho = rho * (reach * n / needed)
    W = float(np.sum(w * dx))
    lo_c, hi_c = 0.0, n / max(W, 1e-300)
    for _ in range(60):
        mid = 0.5 * (lo_c + hi_c)
        if np.sum(np.maximum(mid * w, rho) * dx) > n:
            hi_c = mid
        else:
            lo_c = mid
    d = np.maximum(lo_c * w, rho)
    return d, needed, float(np.sum(dx[rho > lo_c * w]) / np.sum(dx))


def refine_levels(levels, m, periodic, edges=None, w=None):
    """Levels with ``m[c]`` steps in cell ``c``; ``off[c]``: the refined index of level ``c``.

    With a width density (``edges, w`` from :func:`width_density` over the same coordinate) the
    steps are even in physical length along the coordinate rather than in the coordinate itself:
    in a cell next to a puncture, where the conformal factor falls off fast (a pole of a closed
    surface, where every strip of a family meets), even steps of the coordinate would put most
    of the sub-quads in the last millimetres before the point, all of them needle-thin.
    """
    levels = np.asarray(levels, float)
    nxt = np.append(levels[1:], levels[0] + 1.0) if periodic else levels[1:]
    if w is None:
        parts = [levels[c] + (nxt[c] - levels[c]) * np.arange(m[c]) / m[c] for c in range(len(nxt))]
    else:
        edges = np.asarray(edges, float)
        w = np.asarray(w, float)
        w = np.maximum(w, 1e-9 * max(float(w.max()), 1e-300))  # a strictly increasing measure
        W = np.concatenate([[0.0], np.cumsum(w * np.diff(edges))])
        if periodic:  # two periods of the measure, so a cell may run across the end of one
            span = edges[-1] - edges[0]
            edges = np.concatenate([edges, edges[1:] + span])
            W = np.concatenate([W, W[1:] + W[-1]])
            base = edges[0] + np.floor((levels - edges[0]) / span) * span
        else:
            base = np.full(len(levels), edges[0])
        parts = []
        for c in range(len(nxt)):
            a = np.interp(levels[c] - base[c] + edges[0], edges, W)
            b = np.interp(nxt[c] - base[c] + edges[0], edges, W)
            parts.append(np.interp(a + (b - a) * np.arange(m[c]) / m[c], W, edges) - edges[0] + base[c])
    off = np.concatenate([[0], np.cumsum(m)])
    sub = np.concatenate(parts + ([] if periodic else [levels[-1:]]))
    for c in range(len(nxt)):  # the crossing levels themselves, bit for bit
        sub[off[c]] = levels[c]
    return sub, off


def midpoints(levels, periodic):
    levels = np.asarray(levels, float)
    nxt = np.append(levels[1:], levels[0] + 1.0) if periodic else levels[1:]
    return 0.5 * (levels[:len(nxt)] + nxt)
