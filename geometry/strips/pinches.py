"""Pinched strips: a strip narrower than the paper's minimum over a short stretch, between wide ones.

The regrouping (:mod:`geometry.strips.widths`) ends strips in pairs where a family's leaves crowd.
Where one strip alone narrows (the Kitten's 2.2 mm h strip between 7 mm ones, for two crossings),
no block of four can take it: a block pairs it with a neighbour and the other half with the two
beyond, which stand off the surface further than the sag tolerance. Its two cut lines are eased
apart there instead: each moves along the rungs into the strip beside it, by as much as brings the
strip to the minimum, tapering to nothing over a few rungs on either side. Where the strip beside
has less to give, its far line moves on by the rest (up to three strips on each side), and no
strip that gives width goes under the minimum for it. The rungs keep their level of the other
coordinate, so the crossing stays square to first order; the other family's quads across the moved
line follow it (their rungs between the lines are respaced in proportion), and both families keep
sharing every crossing point.

Everything is in the family's grid of points ``P[i, line]`` (:mod:`geometry.strips.widths`) and the
strip frame's coordinates: a line's offsets are levels of its own coordinate, per rung.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .crossings import locate_points
from .widths import tip_rungs

__all__ = ["pinch_offsets", "ease_pinches"]

# A strip is pinched, not crowded, where it keeps at least this share of the minimum: narrower
# ones are left to the regrouping's blocks, or reported.
PINCH_SHARE = 0.5
# A line moves into its neighbour by at most this share of the neighbour's level gap, so the
# neighbour's cell centre (its crossing mark) stays inside it.
MOVE_SHARE = 0.4
# Rungs over which the offset tapers to nothing on each side of the pinch.
TAPER_RUNGS = 4
# The width comes from up to this many strips on each side, the nearest first (a strip beside
# the boundary, or beside one only a little wider than the minimum, takes it from further on).
REACH = 3


def _dilate(x, radius: int, periodic: bool):
    """Tent dilation along axis 1 of a non-negative ``x``: ``max_j x[:, j] (1 - |i - j| / (radius + 1))``."""
    out = x.copy()
    A = x.shape[1]
    for s in range(1, radius + 1):
        w = 1.0 - s / (radius + 1)
        for shift in (s, -s):
            if periodic:
                moved = np.roll(x, shift, axis=1)
            else:
                moved = np.zeros_like(x)
                if shift > 0:
                    moved[:, shift:] = x[:, :A - shift]
                else:
                    moved[:, :A + shift] = x[:, -shift:]
            out = np.maximum(out, w * moved)
    return out


def _tapers(d, alive, periodic_along: bool, target: float):
    """``(n, A) bool``: the rungs of each strip's tapered tips, at both ends of each of its pieces
    (runs where it is present) as :func:`geometry.strips.widths.tip_rungs` finds them."""
    n, A = d.shape
    tip = np.zeros((n, A), bool)
    for k in np.flatnonzero((alive & (d < target)).any(axis=1)):
        a = alive[k]
        if a.all() and periodic_along:
            continue  # a closed strip has no ends
        if periodic_along:  # start the walk at an absent rung, so no piece wraps the seam
            order = np.roll(np.arange(A), -int(np.flatnonzero(~a)[0]))
        else:
            order = np.arange(A)
        edges = np.flatnonzero(np.diff(np.r_[0, a[order].astype(np.int8), 0]))
        for r0, r1 in zip(edges[::2], edges[1::2]):  # a piece: rungs r0 .. r1 - 1
            piece = order[r0:r1]
            tip[k, piece] = tip_rungs(d[k, piece], target)
    return tip


def pinch_offsets(P, levels, lo, hi, periodic_along: bool, periodic_across: bool, target: float):
    """Level offsets of a family's cut lines, per rung, that widen its pinched strips to ``target``.

    A strip is pinched at a rung where it is narrower than ``target`` but at least
    ``PINCH_SHARE`` of it, outside its tapered tips, and the strips on its two sides (up to
    ``REACH`` each, the nearest first) can give the difference and stay at ``target`` or wider.
    Its lower line then moves down and its upper line up, by half the difference each where both
    sides can give it (otherwise the one that can, all of it); where a neighbour gives less than
    that, its far line moves on by the rest. Each move is converted to levels by the width per
    level, at that rung, of the strip the line moves into.

    Parameters
    ----------
    P : (A, L, 3) float
        The family's grid: ``A`` rungs along the strips, ``L`` cut lines.
    levels : (L,) float
        The cut lines' levels of the family's coordinate (in ``[0, 1)`` for a closed family).
    lo, hi : (n, A) int
        Each strip's two lines at every rung (:func:`geometry.strips.widths.strip_lines`; a strip
        absent there has ``lo == hi``).
    periodic_along, periodic_across : bool
        Closed strips (the rungs wrap); a closed family (the lines wrap).
    target : float
        The width to widen to (length units of ``P``).

    Returns
    -------
    offsets : (A, L) float
        Each line's offset at each rung, in levels; 0 where it stays. Only lines that bound a strip
        at a rung move there; an open family's first and last lines (the boundary) never move.
    """
    P = np.asarray(P, float)
    levels = np.asarray(levels, float)
    lo, hi = np.asarray(lo, np.int64), np.asarray(hi, np.int64)
    A, L = P.shape[:2]
    n = lo.shape[0]
    if n < 3:
        return np.zeros((A, L))
    rung = np.broadcast_to(np.arange(A), lo.shape)
    alive = lo != hi
    d = np.where(alive, np.linalg.norm(P[rung, hi] - P[rung, lo], axis=2), 0.0)  # (n, A)
    gap = levels[hi] - levels[lo]
    if periodic_across:
        gap = np.mod(gap, 1.0)
    # The strip that starts (ends) at each line, per rung; -1 where none.
    starts = np.full((L, A), -1, np.int64)
    ends = np.full((L, A), -1, np.int64)
    k = np.broadcast_to(np.arange(n)[:, None], lo.shape)
    starts[lo[alive], rung[alive]] = k[alive]
    ends[hi[alive], rung[alive]] = k[alive]
    above = starts[hi, rung]  # (n, A)
    below = ends[lo, rung]
    need = target - d
    pinched = alive & (need > 0) & (d >= PINCH_SHARE * target)
    if not pinched.any():
        return np.zeros((A, L))
    pinched &= ~_tapers(d, alive, periodic_along, target)  # a tip narrows to its end: not a pinch
    if not pinched.any():
        return np.zeros((A, L))

    def of(x, idx):
        return np.where(idx >= 0, x[np.maximum(idx, 0), rung], 0.0)

    # The strips beside each strip, nearest first, on each side (-1 past the boundary).
    reach = max(1, min(REACH, (n - 1) // 2))
    sides = {}
    for side, first, bound, owner in (("below", below, lo, ends), ("above", above, hi, starts)):
        chain = [first]
        for _ in range(reach - 1):
            c = chain[-1]
            chain.append(np.where(c >= 0, owner[bound[np.maximum(c, 0), rung], rung], -1))
        rooms = [np.where(c >= 0, of(d, c) - target, 0.0).clip(min=0.0) for c in chain]
        sides[side] = (chain, rooms, sum(rooms))
    down = np.minimum(0.5 * need, sides["below"][2])
    up = np.minimum(need - down, sides["above"][2])
    down = np.minimum(need - up, sides["below"][2])
    ok = pinched & (down + up >= need - 1e-9 * target)
    raise_line = np.zeros((L, A))  # a strip's upper line moves up, into the strip above
    lower_line = np.zeros((L, A))  # its lower line down, into the strip below
    for side, amount, out in (("below", down, lower_line), ("above", up, raise_line)):
        chain, rooms, _ = sides[side]
        bound = lo if side == "below" else hi
        line = bound  # the line moved next: the pinched strip's own, then each neighbour's far one
        left = np.where(ok, amount, 0.0)  # how far it moves: what the strips beyond still give
        for c, room in zip(chain, rooms):
            move = (left > 0) & (c >= 0)
            if not move.any():
                break
            with np.errstate(divide="ignore", invalid="ignore"):
                lv = np.where(move, left * of(gap, c) / of(d, c), 0.0)
            np.maximum.at(out, (line[move], rung[move]), np.nan_to_num(lv[move]))
            left = np.where(move, left - np.minimum(left, room), 0.0)
            line = np.where(c >= 0, bound[np.maximum(c, 0), rung], line)
    raise_line = _dilate(raise_line, TAPER_RUNGS, periodic_along)
    lower_line = _dilate(lower_line, TAPER_RUNGS, periodic_along)
    # A line moves only where it bounds the strip it moves into, by at most MOVE_SHARE of its gap.
    gap_into_above = np.where(starts >= 0, gap[np.maximum(starts, 0), np.arange(A)], 0.0)
    gap_into_below = np.where(ends >= 0, gap[np.maximum(ends, 0), np.arange(A)], 0.0)
    raise_line = np.minimum(raise_line, MOVE_SHARE * gap_into_above)
    lower_line = np.minimum(lower_line, MOVE_SHARE * gap_into_below)
    both = (raise_line > 0) & (lower_line > 0)  # two pinches pulling one line both ways: it stays
    off = np.where(both, 0.0, raise_line - lower_line)  # (L, A)
    if not periodic_across:
        off[[0, L - 1]] = 0.0
    # Along the tapers the lines move into strips that may be narrower than at the pinch: no strip
    # that gives width goes under the target for it (to first order in the moves).
    rung_of_line = np.broadcast_to(np.arange(A), (L, A))
    for _ in range(2):
        into = np.where(off > 0, starts, ends)  # the strip each line moves into
        k_into = np.maximum(into, 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            mm = np.where(into >= 0, off * d[k_into, rung_of_line] / gap[k_into, rung_of_line], 0.0)
        mm = np.nan_to_num(mm)
        top, bottom = mm[hi, rung], mm[lo, rung]  # each strip's upper and lower line's moves (mm, up)
        taken = np.where(alive, np.maximum(-top, 0.0) + np.maximum(bottom, 0.0), 0.0)
        given = np.where(alive, np.maximum(top, 0.0) + np.maximum(-bottom, 0.0), 0.0)
        allowed = np.maximum(d - target, 0.0) + given
        over = alive & ~pinched & (taken > allowed + 1e-12 * target)
        if not over.any():
            break
        f = np.where(over, allowed / np.maximum(taken, 1e-300), 1.0)
        scale = np.ones((L, A))
        for bound, moving in ((hi, top < 0), (lo, bottom > 0)):
            sel = over & moving
            np.minimum.at(scale, (bound[sel], rung[sel]), f[sel])
        off = off * scale
    return off.T  # (A, L)


def _shifted(x, knots, offsets, periodic: bool):
    """``x`` moved by the offsets of the knots it lies between, interpolated linearly (one row)."""
    if periodic:
        return x + np.interp(x, knots, offsets, period=1.0)
    return x + np.interp(x, knots, offsets)


def ease_pinches(V, F, st, frame, levels, sub_s, sub_t, off_s, off_t, grid_h, grid_v, bounds, target: float):
    """Both families' grids with their pinched strips eased to ``target`` (:func:`pinch_offsets`).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    st : (m, 3, 2) float
    frame : StripFrame
    levels : dict
        ``{"h": (Lh,), "v": (Lv,)}`` the cut lines' levels.
    sub_s, sub_t : (A_s,), (A_t,) float
        The refined levels along the h strips (``s``) and the v strips (``t``).
    off_s, off_t : int arrays
        The refined level of each v (h) cut line: ``sub_s[off_s[j]] == levels["v"][j]``.
    grid_h, grid_v : Crossings
        The h grid (``pid (A_s, Lh)``) and the v grid (``pid (Lv, A_t)``).
    bounds : tuple
        ``((lo_h, hi_h), (lo_v, hi_v))``: each family's strips' lines at every rung, as regrouped
        (:func:`geometry.strips.widths.strip_lines`).
    target : float

    Returns
    -------
    grid_h, grid_v : Crossings
        Copies with the moved points (the same objects where nothing moves).
    info : dict
        ``moved_points`` per family's grid, ``lines`` (how many lines moved somewhere).
    """
    ps, pt = frame.periodic_s, frame.periodic_t
    lh, lv = np.asarray(levels["h"], float), np.asarray(levels["v"], float)
    Ph = grid_h.points[grid_h.pid]                    # (A_s, Lh, 3)
    Pv = grid_v.points[grid_v.pid].transpose(1, 0, 2)  # (A_t, Lv, 3)
    (lo_h, hi_h), (lo_v, hi_v) = bounds
    dt = pinch_offsets(Ph, lh, lo_h, hi_h, ps, pt, target)  # (A_s, Lh): t offsets of the h lines per h rung
    ds = pinch_offsets(Pv, lv, lo_v, hi_v, pt, ps, target)  # (A_t, Lv): s offsets of the v lines per v rung
    info = {"lines": {"h": int((dt != 0).any(axis=0).sum()), "v": int((ds != 0).any(axis=0).sum())}}
    if not (dt.any() or ds.any()):
        return grid_h, grid_v, {**info, "moved_points": {"h": 0, "v": 0}}
    sub_s, sub_t = np.asarray(sub_s, float), np.asarray(sub_t, float)
    # The h grid's point (i, L) at (sub_s[i], lh[L]): t by the h line's own offset, s by the v
    # lines' offsets at the v rung that is h line L, between the v lines it lies.
    s_h0, t_h0 = np.meshgrid(sub_s, lh, indexing="ij")  # (A_s, Lh)
    s_h, t_h = s_h0.copy(), t_h0 + dt
    for L in range(len(lh)):
        if ds[off_t[L]].any():
            s_h[:, L] = _shifted(s_h0[:, L], lv, ds[off_t[L]], ps)
    # The v grid's point (j, r) at (lv[j], sub_t[r]): the mirror.
    s_v0, t_v0 = np.meshgrid(lv, sub_t, indexing="ij")  # (Lv, A_t)
    s_v, t_v = s_v0 + ds.T, t_v0.copy()
    for j in range(len(lv)):
        if dt[off_s[j]].any():
            t_v[j] = _shifted(t_v0[j], lh, dt[off_s[j]], pt)
    out, moved = [], {}
    for fam, grid, s_new, t_new, s_old, t_old in (("h", grid_h, s_h, t_h, s_h0, t_h0),
                                                  ("v", grid_v, s_v, t_v, s_v0, t_v0)):
        change = (s_new != s_old) | (t_new != t_old)
        moved[fam] = int(change.sum())
        if not moved[fam]:
            out.append(grid)
            continue
        s_q, t_q = s_new[change], t_new[change]
        pts, face, bary = locate_points(V, F, st, frame, np.mod(s_q, 1.0) if ps else s_q,
                                        np.mod(t_q, 1.0) if pt else t_q)
        ids = grid.pid[change]
        points, faces, barys = grid.points.copy(), grid.face.copy(), grid.bary.copy()
        points[ids], faces[ids], barys[ids] = pts, face, bary
        out.append(dataclasses.replace(grid, points=points, face=faces, bary=barys))
    return out[0], out[1], {**info, "moved_points": moved}
