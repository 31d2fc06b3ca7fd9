"""Cut lines placed by the measured sag of the strips' rungs, where the curvature estimate fails.

The estimate fails where a strip is as wide as the surface is round (a neck, an ear, a body on a
thin handle, which a conformal map shrinks to a small disk of enormous conformal factor): there
``k w**2 / 8`` grows without bound while the true sag cannot exceed the size of the feature, and
narrowing by it starves the wrong strips. :func:`chord_sag_table` measures instead how far the
surface stands off the rungs of every candidate strip on a grid of surface points, and
:func:`minimax_levels` places the cut lines by a greedy cover: each strip as wide as its measured
sag allows, no wider than a width cap, the tolerance raised to the smallest the count can keep.
"""
from __future__ import annotations

import numpy as np

from .crossings import locate_crossings
from .levels import midpoints, place_levels, width_density

__all__ = ["chord_sag_table", "sag_reach", "minimax_levels", "smallest_feasible", "sag_levels", "strip_sags"]

# The share of a leaf's length, its widest, that the grid's greatest width leaves out
# (:func:`geometry.strips.levels.width_density`): no band of the surface, but a few faces folded or
# crushed in the conformal image, whose conformal factor is no width.
SKIP = 1e-3


def chord_sag_table(P, periodic: bool, lengths):
    """Measured sag of every strip of a family on a grid of surface points, by start and length.

    Parameters
    ----------
    P : (m, N, 3) float
        ``m`` curves across the family's leaves (each at one value of the other coordinate),
        sampled at ``N`` evenly spaced levels of the family's coordinate (periodic: ``N`` levels of
        one period; bounded: ``N = bins + 1`` levels from one end to the other).
    periodic : bool
    lengths : (L,) int
        Strip lengths in grid steps, increasing.

    Returns
    -------
    sag : (L, bins) float
        ``sag[l, a]``: the greatest distance of the curves from their chords between levels ``a``
        and ``a + lengths[l]`` (clipped at the end of a bounded range), made non-decreasing in the
        length. A strip's flat quads span its width along such chords (its rungs), so this is how
        far they stand off the surface across the strip: measured, not estimated from curvature,
        and right where a strip is as wide as the surface is round (a neck, an ear), where the
        estimate ``k w**2 / 8`` fails.
    """
    P = np.asarray(P, np.float32)
    m, N = P.shape[:2]
    # Coordinates first: the dot products below sum over a leading axis of three, which numpy does
    # as whole-array additions (summing a trailing axis of three was most of this function's time).
    C = np.ascontiguousarray(np.moveaxis(P, -1, 0))  # (3, m, N)
    bins = N if periodic else N - 1
    a = np.arange(bins)
    A = C[:, :, a]  # (3, m, bins)
    out = np.zeros((len(lengths), bins))
    for li, L in enumerate(lengths):
        L = int(L)
        if L < 2:
            continue
        K = min(L - 1, 5)
        b = a + min(L, bins) if periodic else np.minimum(a + L, bins)
        inner = np.rint(a[:, None] + (b - a)[:, None] * np.arange(1, K + 1) / (K + 1)).astype(np.int64)
        if periodic:
            b, inner = b % N, inner % N
        d = C[:, :, b] - A
        dd = np.maximum((d * d).sum(0), 1e-30)  # (m, bins)
        r = C[:, :, inner] - A[:, :, :, None]  # (3, m, bins, K)
        along = (r * d[:, :, :, None]).sum(0)
        # Distance from the chord's line (the inner points of a strip project inside its rung).
        d2 = (r * r).sum(0) - along * along / dd[:, :, None]
        out[li] = np.sqrt(np.maximum(d2.max(axis=(0, 2)), 0.0))
    return np.maximum.accumulate(out, axis=0)


def sag_reach(table, lengths, tol: float):
    """The longest strip from each grid level whose measured sag stays within ``tol``.

    Parameters
    ----------
    table : (L, bins) float
        From :func:`chord_sag_table`.
    lengths : (L,) int
    tol : float

    Returns
    -------
    reach : (bins,) float
        In grid steps, at least ``lengths[0]``; interpolated by the sag between listed lengths;
        ``bins`` (no limit) where even the longest listed strip stays within ``tol``.
    """
    lengths = np.asarray(lengths, float)
    bins = table.shape[1]
    idx = np.arange(bins)
    last = np.clip((table <= tol).sum(axis=0) - 1, 0, len(lengths) - 1)
    nxt = np.minimum(last + 1, len(lengths) - 1)
    # Interpolated in the square root of the sag, which grows about as the square of the length.
    s0, s1 = np.sqrt(table[last, idx]), np.sqrt(table[nxt, idx])
    q = np.sqrt(tol)
    frac = np.where((nxt > last) & (s1 > s0), np.clip((q - s0) / np.maximum(s1 - s0, 1e-300), 0, 1), 0.0)
    reach = lengths[last] + frac * (lengths[nxt] - lengths[last])
    # Within tol at every listed length: as long as the width allows.
    return np.where(table[-1, idx] <= tol, float(bins), reach)


def _greedy(reach, cum, n_max, periodic, x0, width):
    """Greedy covers of the grid from the starts ``x0`` (grid units, ``(S,)``): each strip as long
    as the sag (``reach``: ``(bins,)``, or ``(S, bins)``, one per cover) and the width cap
    (``width``: None, one, or ``(S,)``) allow. Returns the cut points ``(S, n_max + 2)`` (NaN past
    the end) and the number of strips of each cover (``n_max + 1``: more were needed)."""
    bins = reach.shape[-1]
    total = cum[-1]
    knots = np.arange(bins + 1, dtype=float)
    S = len(x0)
    end = x0 + bins if periodic else np.full(S, float(bins))
    cuts = np.full((S, n_max + 2), np.nan)
    cuts[:, 0] = x0
    x = x0.astype(float).copy()
    count = np.zeros(S, np.int64)
    for k in range(1, n_max + 2):
        live = x < end - 1e-9
        if not live.any():
            break
        fl = np.floor(x + 1e-9)
        i = fl.astype(np.int64)
        i = i % bins if periodic else np.minimum(i, bins - 1)
        # A strip from inside step i is part of the strip from the step's start: it may end where
        # that one does.
        r = reach[i] if reach.ndim == 1 else reach[np.arange(S), i]
        y = np.maximum(fl + np.maximum(r, 1.0), x + 1e-3)
        if width is not None:
            turns = np.floor(x / bins) if periodic else np.zeros(S)
            c = np.interp(x - turns * bins, knots, cum) + turns * total + width
            t2 = np.floor(c / total) if periodic else np.zeros(S)
            c2 = c - t2 * total if periodic else np.minimum(c, total)
            y = np.minimum(y, t2 * bins + np.interp(c2, cum, knots))
        y = np.minimum(np.maximum(y, x + 1e-6), end)
        x = np.where(live, y, x)
        cuts[live, k] = y[live]
        count += live
    return cuts, count


def _relax(cuts, reach, cum, periodic, width, passes: int = 30):
    """Even out a greedy cover: move each inner cut toward the width midpoint of its neighbours.

    The greedy makes every strip as long as allowed and leaves the slack in one sliver before
    each narrow region. Each cut goes to the point halving the mean physical width of its two
    strips, or as far toward it as both strips still meet the sag (``reach``) and the width cap
    (to 1/256 of the way); repeated, the slack spreads over the strips whose sag leaves room.
    """
    bins = len(reach)
    knots = np.arange(bins + 1, dtype=float)
    total = cum[-1]
    c = np.asarray(cuts, float).copy()

    def W(x):
        t = np.floor(x / bins) if periodic else 0.0
        return np.interp(x - t * bins, knots, cum) + t * total

    def X(w):
        t = np.floor(w / total) if periodic else 0.0
        return np.interp(w - t * total, cum, knots) + t * bins

    def ok(a, b):  # whether a strip from a to b keeps the sag and the cap (either may be an array)
        fl = np.floor(a + 1e-9)
        i = fl.astype(np.int64) % bins if periodic else np.minimum(fl.astype(np.int64), bins - 1)
        return (b - fl <= np.maximum(reach[i], 1.0) + 1e-9) & (W(b) - W(a) <= width * (1 + 1e-9) + 1e-12)

    # The fractions of the way toward the target tried at once (a bisection's 8 steps' grid).
    frac = np.arange(257) / 256.0
    for p in range(passes):
        moved = 0.0
        # Every other cut at once (its neighbours stay), then the rest: a red-black sweep, whose
        # fixed point is the one-by-one sweep's, done in numpy.
        for first in ((1, 2) if p % 2 == 0 else (2, 1)):
            ks = np.arange(first, len(c) - 1, 2)
            if not len(ks):
                continue
            a, x, b = c[ks - 1, None], c[ks], c[ks + 1, None]
            target = X(0.5 * (W(a[:, 0]) + W(b[:, 0])))
            y = x[:, None] + frac * (target - x)[:, None]  # (cuts, 257)
            good = ok(a, y) & ok(y, b)
            # As far toward the target as both strips stay sound (the first fraction that is not).
            j = np.where(good[:, -1], 256, np.maximum(np.argmin(good, axis=1) - 1, 0))
            y = y[np.arange(len(ks)), j]
            moved = max(moved, float(np.abs(y - x).max()))
            c[ks] = y
        if moved < 1e-3:
            break
    return c


def smallest_feasible(feasible, lo: float, hi: float, steps: int) -> float:
    """Bisection: the smallest value in ``[lo, hi]`` (to ``(hi - lo) / 2**steps``) where
    ``feasible`` holds, for a ``feasible`` that holds at ``hi`` and stays true above where it
    starts to."""
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return hi


def smallest_feasible_many(feasible, lo: float, hi: float, steps: int, bits: int = 4) -> float:
    """:func:`smallest_feasible` on the same grid of ``(hi - lo) / 2**steps``, testing ``2**bits - 1``
    values at a time: ``feasible`` takes ``(k,)`` values and returns ``(k,)`` bool."""
    while steps > 0:
        b = min(bits, steps)
        k = 2 ** b
        pts = lo + (hi - lo) * np.arange(1, k) / k
        ok = np.flatnonzero(np.asarray(feasible(pts), bool))
        j = int(ok[0]) if len(ok) else k - 1  # the first feasible inner point (k - 1: none, hi stays)
        lo, hi = (float(pts[j - 1]) if j > 0 else lo), (float(pts[j]) if j < k - 1 else hi)
        steps -= b
    return hi


def minimax_levels(table, lengths, knots, cum, n: int, periodic: bool, tol: float, starts: int = 8):
    """Cut lines of one family: strips within ``tol`` of the surface, then as even as possible.

    Greedy cover of the family's range by strips as wide as the measured sag allows
    (:func:`sag_reach`) and no wider than a width cap; the cap is the smallest that needs no more
    than ``n`` strips. When ``n`` strips cannot keep every strip within ``tol``, the tolerance is
    raised to the smallest one they can keep (the minimax sag on the grid). Greedy covering from a
    start is optimal for a sag that grows with the strip; a periodic family tries ``starts`` starts.

    Parameters
    ----------
    table, lengths
        From :func:`chord_sag_table`, on the grid of levels ``knots``.
    knots : (bins + 1,) float
        The grid's levels, increasing (periodic: the last is the first plus the period).
    cum : (bins + 1,) float
        The mean physical width from ``knots[0]`` to each knot
        (:func:`geometry.strips.levels.width_density`, integrated).
    n : int
    periodic : bool
    tol : float
        Length units of the mesh.

    Returns
    -------
    levels : (n,) or (n + 1,) float
        Increasing; a periodic family's first cut line may lie anywhere in its period.
    info : dict
        ``strips_needed`` (the fewest strips within ``tol`` on the grid), ``tolerance_used`` (length
        units), ``narrowed_fraction`` (share of the range where the sag, not the width cap, ends
        a strip).
    """
    bins = table.shape[1]
    x0 = np.arange(starts) * bins / starts if periodic else np.zeros(1)

    def best(sig, width, n_max):
        reach = sag_reach(table, lengths, sig)
        cuts, count = _greedy(reach, cum, n_max, periodic, x0, width)
        k = int(np.argmin(count))
        return (cuts[k, :count[k] + 1] if count[k] <= n_max else None), reach

    def fits(sigs, widths, n_max):
        # Whether some start's greedy cover keeps to n_max strips, for each (sig, width) at once.
        S = len(x0)
        reach = np.repeat(np.stack([sag_reach(table, lengths, x) for x in np.atleast_1d(sigs)]), S, axis=0)
        if len(reach) == S:
            reach = reach[0]
        k = max(np.size(sigs), np.size(widths))
        w = None if widths is None else np.repeat(np.broadcast_to(widths, (k,)), S)
        _, count = _greedy(reach, cum, n_max, periodic, np.tile(x0, k), w)
        return count.reshape(k, S).min(axis=1) <= n_max

    cover, _ = best(tol, None, bins + 1)
    needed = len(cover) - 1 if cover is not None else bins + 1
    sig = tol
    if needed > n:
        sig = smallest_feasible_many(lambda x: fits(x, None, n), tol, max(float(table.max()), tol) * 1.001, 24)
    # The smallest width cap with no more than n strips at that tolerance.
    width = smallest_feasible_many(lambda w: fits(sig, w, n), 0.0, float(cum[-1]), 30)
    cuts, reach = best(sig, width, n)
    cuts = _relax(cuts, reach, cum, periodic, width)
    while len(cuts) - 1 < n:  # fewer strips than asked: halve the widest
        k = int(np.argmax(np.diff(cuts)))
        cuts = np.insert(cuts, k + 1, 0.5 * (cuts[k] + cuts[k + 1]))
    fl = np.floor(cuts[:-1] + 1e-9)
    by_sag = float(np.sum(np.where(cuts[1:] - fl >= reach[fl.astype(np.int64) % bins] - 1e-3, np.diff(cuts), 0.0)))
    grid = np.arange(bins + 1, dtype=float)
    if periodic:
        period = knots[-1] - knots[0]
        x = np.mod(cuts[:-1], bins)
        levels = np.sort((np.interp(x, grid, knots) - knots[0]) % period) + knots[0]
    else:
        levels = np.interp(cuts, grid, knots)
        levels[0], levels[-1] = knots[0], knots[-1]
    return levels, {"strips_needed": int(needed), "tolerance_used": float(sig),
                    "narrowed_fraction": by_sag / float(cuts[-1] - cuts[0])}


def _grid_densities(V, F, st, frame, axis, bins: int, curves: int):
    """Where the sag grid samples one family: its levels' density and the curves along its leaves.

    Grid levels are spaced by the greatest width along each level as much as by the mean: fine
    where some leaf crosses a region of large conformal factor, where the narrow strips go. The
    curves along the leaves are spaced by the leaves' greatest length (the widest point of the other
    family's density) as much as by their mean: where the conformal factor peaks (a body on a thin
    handle, an ear, is a small disk of the conformal image) the strips are widest and sag most. The
    greatest widths leave out the widest ``SKIP`` of each leaf: on the Bimba five crushed faces of
    the ear (10**4 times the median conformal factor) took half the grid into one point, and the
    rest of the surface, sampled 5 inner points to a rung, passed as flat.

    Returns
    -------
    e_a, d_a : (4 bins + 1,), (4 bins,) float
        The density of the grid's levels across the family (for :func:`place_levels`).
    along : (curves,) float
        The other coordinate's levels of the curves (inside a bounded range, off its ends).
    """
    plo, phi_ = frame.s_range if axis == 1 else frame.t_range
    pper = frame.periodic_s if axis == 1 else frame.periodic_t
    e_a, a_max = width_density(V, F, st, frame, axis, 4 * bins, power=np.inf, skip=SKIP)
    _, a_mean = width_density(V, F, st, frame, axis, 4 * bins)
    e_o, w_max = width_density(V, F, st, frame, 1 - axis, 4 * curves, power=np.inf, skip=SKIP)
    _, w_mean = width_density(V, F, st, frame, 1 - axis, 4 * curves)
    along = place_levels(plo, phi_, curves, pper, e_o, w_max / w_max.sum() + w_mean / w_mean.sum())
    if not pper:
        along = midpoints(along, False)
    return e_a, a_max / a_max.sum() + a_mean / a_mean.sum(), along


def _curves(V, F, st, frame, axis, along, across):
    """The surface points of the curves ``along`` at the levels ``across``: ``(curves, levels, 3)``."""
    if axis == 1:
        g = locate_crossings(V, F, st, frame, along, across)
        return g.points[g.pid]
    g = locate_crossings(V, F, st, frame, across, along)
    return g.points[g.pid].transpose(1, 0, 2)


def sag_levels(V, F, st, frame, axis, n, tol, diag, dens, curves: int = 128, per_strip: int = 12):
    """Cut lines of one family: even mean widths except where the measured sag needs narrower strips.

    The surface is sampled on a grid: ``per_strip`` levels per strip across the family (spaced by
    the mean and the greatest width along each level) at ``curves`` places along its leaves
    (:func:`_grid_densities`); :func:`geometry.strips.measured_levels.chord_sag_table` measures how
    far the surface stands off the rungs of every strip of the grid, and
    :func:`geometry.strips.measured_levels.minimax_levels` places the cut lines.
    """
    per = frame.periodic_t if axis == 1 else frame.periodic_s
    lo, hi = frame.t_range if axis == 1 else frame.s_range
    bins = int(np.clip(per_strip * n, 96, 768))
    e_a, d_a, along = _grid_densities(V, F, st, frame, axis, bins, curves)
    knots = place_levels(lo, hi, bins, False, e_a, d_a)
    P = _curves(V, F, st, frame, axis, along, knots[:-1] if per else knots)
    lengths = np.unique(np.rint(np.geomspace(1, min(8 * per_strip, bins // 2 if per else bins), 14)).astype(np.int64))
    table = chord_sag_table(P, per, lengths)
    edges, w = dens
    W = np.concatenate([[0.0], np.cumsum(w * np.diff(edges))])
    cum = np.interp(knots, edges, W)
    levels, info = minimax_levels(table, lengths, knots, cum, n, per, tol)
    return levels, {"strips_needed": info["strips_needed"], "narrowed_fraction": round(info["narrowed_fraction"], 3),
                    "placement": "measured", "tolerance_used_rel_diagonal": round(info["tolerance_used"] / diag, 5)}


def strip_sags(V, F, st, frame, axis, levels, which, curves: int = 256, across: int = 32):
    """Measured sag of chosen strips of a placement, sampled finer than the placement's grid.

    Each strip between its cut lines is sampled at ``across`` levels (spaced by the grid's density,
    :func:`_grid_densities`) on ``curves`` curves along its leaves; its sag is the greatest distance
    of those points from the chords between the strip's two cut lines: how far its rungs stand
    off the surface, checked independently of the grid the placement was made on.

    Parameters
    ----------
    levels : (k,) float
        A placement of the family's cut lines (as :func:`sag_levels` returns them).
    which : (q,) int
        Strips to measure: strip ``i`` lies between ``levels[i]`` and the next cut line.

    Returns
    -------
    sag : (q,) float
        Length units of the mesh.
    """
    per = frame.periodic_t if axis == 1 else frame.periodic_s
    lo, hi = frame.t_range if axis == 1 else frame.s_range
    lv = np.asarray(levels, float)
    nxt = np.append(lv[1:], lv[0] + (hi - lo)) if per else lv[1:]
    which = np.asarray(which, np.int64)
    e_a, d_a, along = _grid_densities(V, F, st, frame, axis, across * len(lv), curves)
    W = np.concatenate([[0.0], np.cumsum(d_a * np.diff(e_a))])
    period = hi - lo

    def cum(x):  # the grid density's integral, continued over the turns of a closed family
        turns = np.floor((x - lo) / period) if per else np.zeros_like(x)
        return np.interp(x - turns * period, e_a, W) + turns * W[-1]

    def inv(c):
        turns = np.floor(c / W[-1]) if per else np.zeros_like(c)
        return np.interp(c - turns * W[-1], W, e_a) + turns * period

    frac = np.linspace(0.0, 1.0, across + 1)
    x = inv(cum(lv[which])[:, None] + (cum(nxt[which]) - cum(lv[which]))[:, None] * frac)  # (q, across + 1)
    x[:, 0], x[:, -1] = lv[which], nxt[which]
    flat = np.unique(np.mod(x - lo, period) + lo if per else x)
    P = _curves(V, F, st, frame, axis, along, flat)  # (curves, levels, 3)
    col = np.searchsorted(flat, np.mod(x - lo, period) + lo if per else x)
    col = np.minimum(col, len(flat) - 1)
    Q = P[:, col]  # (curves, q, across + 1, 3)
    A, d = Q[:, :, :1], Q[:, :, -1:] - Q[:, :, :1]
    r = Q - A
    dd = np.maximum((d * d).sum(-1), 1e-30)
    along_ = (r * d).sum(-1)
    d2 = (r * r).sum(-1) - along_ ** 2 / dd  # distance from the chord's line, squared
    return np.sqrt(np.maximum(d2.max(axis=(0, 2)), 0.0))
