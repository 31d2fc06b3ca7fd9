"""Cut lines on a surface's sharp edges.

A mechanical part (a ring of rectangular section, a washer, a bracket) has sharp edges, and where
one runs along a family's leaves a strip across it would fold its flat rungs over the edge: each
rung is a chord of the corner, and the strips lose the corner's area (a washer of 0.16 by 1.2
section at 24 strips per family: coverage 0.963). A cut line on the edge leaves the fold between
two strips, where the paper has none to make. :func:`crease_levels` finds the levels of a family's
coordinate along which a sharp edge runs; :func:`snap_levels` moves the nearest cut line onto each
and respaces the lines between, keeping the placement's proportions.
"""
from __future__ import annotations

import numpy as np

from .frame import StripFrame

__all__ = ["crease_levels", "snap_levels"]

# An edge is sharp where its two faces' normals differ by more than this (a scan's noise and a
# smooth surface at the mesh's resolution stay far below it).
CREASE_ANGLE_DEG = 35.0
# A crease is a level of a family where it makes at least this share of the level's length.
CREASE_SHARE = 0.8


def _edges_with_faces(F):
    """Interior edges of a manifold mesh with their two faces and the first face's corner."""
    F = np.asarray(F, np.int64)
    m = len(F)
    a, b = F.ravel(), F[:, [1, 2, 0]].ravel()
    face, corner = np.repeat(np.arange(m), 3), np.tile(np.arange(3), m)
    key = np.minimum(a, b) * (F.max() + 1) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    k = key[order]
    twin = np.flatnonzero(k[1:] == k[:-1])
    first, second = order[twin], order[twin + 1]
    return face[first], corner[first], face[second]


def crease_levels(V, F, st, frame: StripFrame, axis: int, n_strips: int,
                  angle_deg: float = CREASE_ANGLE_DEG, share: float = CREASE_SHARE):
    """Levels of one family's coordinate along which a sharp edge of the mesh runs.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    st : (m, 3, 2) float
        :func:`geometry.strips.frame.st_coordinates`.
    frame : StripFrame
    axis : int
        1 for the h family (its cut lines are levels of ``t``), 0 for the v family (``s``).
    n_strips : int
        The family's strips: the level of a crease is found to a twentieth of a strip.
    angle_deg, share : float
        An edge is sharp where its faces' normals differ by more than ``angle_deg``; a level is
        a crease where sharp edges within a twentieth of a strip of it make at least ``share``
        of the level's whole length on the surface (a crease that drifts across the levels, as
        on a part that is not of revolution, is none: no cut line can follow it).

    Returns
    -------
    levels : (c,) float
        Increasing, inside the coordinate's range (its ends, a boundary, are left out).
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    periodic = frame.periodic_t if axis == 1 else frame.periodic_s
    lo, hi = frame.t_range if axis == 1 else frame.s_range
    period = hi - lo
    step = period / max(int(n_strips), 1)
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N /= np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)
    f1, c1, f2 = _edges_with_faces(F)
    sharp = np.einsum("ij,ij->i", N[f1], N[f2]) < np.cos(np.radians(angle_deg))
    if not sharp.any():
        return np.zeros(0)
    f1, c1 = f1[sharp], c1[sharp]
    x0, x1 = st[f1, c1, axis], st[f1, (c1 + 1) % 3, axis]
    length = np.linalg.norm(V[F[f1, (c1 + 1) % 3]] - V[F[f1, c1]], axis=1)
    window = 0.05 * step
    along = np.abs(x1 - x0) < window  # edges along the leaves, not across them
    if not along.any():
        return np.zeros(0)
    x, w = 0.5 * (x0 + x1)[along], length[along]
    if periodic:
        x = np.mod(x - lo, period) + lo
    # Candidates: where most crease length lies, to a fortieth of a strip, half a strip apart.
    bins = max(64, int(np.ceil(period / (0.025 * step))))
    idx = np.clip(((x - lo) / period * bins).astype(np.int64), 0, bins - 1)
    hist = np.bincount(idx, w, bins)
    cand = []
    for i in np.argsort(-hist)[:16]:  # a part has a few creases, each whole along a level
        if hist[i] <= 0.01 * hist.sum():
            break
        centre = lo + (i + 0.5) * period / bins
        sel = _near(x, centre, window, periodic, period)
        dx = x[sel] - centre
        if periodic:  # a crease on the period's seam lies at both ends of the range
            dx = np.mod(dx + period / 2, period) - period / 2
        c = float(centre + np.average(dx, weights=w[sel]))
        if periodic:
            c = float(np.mod(c - lo, period) + lo)
        if all(_gap(c, d, periodic, period) >= 0.5 * step for d in cand):
            cand.append(c)
    out = []
    X = st[:, :, axis]
    span = (X.min(axis=1), X.max(axis=1))
    for c in cand:
        crease = float(w[_near(x, c, window, periodic, period)].sum())
        if crease >= share * _level_length(V, F, X, c, periodic, period, span):
            out.append(c)
    levels = np.sort(np.array(out, float))
    if not periodic:
        levels = levels[(levels > lo + 0.1 * step) & (levels < hi - 0.1 * step)]
    return levels


def _near(x, c, window, periodic, period):
    d = np.abs(x - c)
    return (np.minimum(d, period - d) if periodic else d) < window


def _gap(a, b, periodic, period):
    d = abs(a - b)
    return min(d, period - d) if periodic else d


def _level_length(V, F, x, c, periodic, period, span):
    """Length on the surface of the level set ``x == c`` (``x (m, 3)``: the coordinate at each face
    corner, ``span``: its least and greatest per face; periodic: every turn of ``c`` a face spans)."""
    shifts = [0.0]
    if periodic:
        shifts = list(np.arange(np.floor((span[0].min() - c) / period),
                                np.ceil((span[1].max() - c) / period) + 1) * period)
    total = 0.0
    for sh in shifts:
        f = np.flatnonzero((span[0] < c + sh) & (span[1] >= c + sh))  # the faces the level crosses
        if not len(f):
            continue
        d = x[f] - (c + sh)
        P = V[F[f]]  # (k, 3, 3)
        ends, cut = [], []
        for i, j in ((0, 1), (1, 2), (2, 0)):
            e = (d[:, i] < 0) != (d[:, j] < 0)
            lam = np.where(e, d[:, i] / np.where(e, d[:, i] - d[:, j], 1.0), 0.0)
            ends.append(P[:, i] + lam[:, None] * (P[:, j] - P[:, i]))
            cut.append(e)
        ends, cut = np.stack(ends, axis=1), np.stack(cut, axis=1)  # (k, 3, 3), (k, 3)
        two = cut.sum(axis=1) == 2
        if not two.any():
            continue
        # The two crossed edges of each face hold its segment of the level set.
        first = np.argsort(~cut[two], axis=1, kind="stable")[:, :2]
        Q = ends[two]
        seg = Q[np.arange(len(Q)), first[:, 1]] - Q[np.arange(len(Q)), first[:, 0]]
        total += float(np.linalg.norm(seg, axis=1).sum())
    return total


def snap_levels(levels, creases, lo: float, hi: float, periodic: bool, dens):
    """Move the nearest cut line onto each crease, the lines between respaced in proportion.

    Parameters
    ----------
    levels : (k,) float
        A family's cut lines, increasing (bounded: from ``lo`` to ``hi``; periodic: one period).
    creases : (c,) float
        :func:`crease_levels`.
    lo, hi : float
    periodic : bool
    dens : tuple of (edges, w)
        The family's width density (:func:`geometry.strips.levels.width_density`): the lines
        between two snapped ones keep their places in its integral (their share of the width).

    Returns
    -------
    levels : (k,) float
        A copy. A crease takes a line only where one lies within half a strip of it and no other
        crease has taken it; a bounded family's end lines stay.
    moved : int
        How many lines now lie on creases.
    """
    lv = np.asarray(levels, float).copy()
    if not len(creases) or len(lv) < 2:
        return lv, 0
    edges, w = dens
    period = hi - lo
    W = np.concatenate([[0.0], np.cumsum(w * np.diff(edges))])
    total = W[-1]

    def cum(x):
        turns = np.floor((x - lo) / period) if periodic else np.zeros_like(x)
        return np.interp(x - turns * period, edges, W) + turns * total

    def inv(c):
        turns = np.floor(c / total) if periodic else np.zeros_like(c)
        return np.interp(c - turns * total, W, edges) + turns * period

    free = np.ones(len(lv), bool)
    if not periodic:
        free[[0, -1]] = False
    target = lv.copy()
    fixed = ~free
    for c in np.sort(np.asarray(creases, float)):
        d = np.abs(lv - c)
        if periodic:
            d = np.minimum(d, period - d)
        d[~free] = np.inf
        i = int(np.argmin(d))
        # Half the strip on the crease's side: the spacing to the neighbour it moves toward.
        j = (i + (1 if (c - lv[i]) % period < period / 2 else -1)) % len(lv) if periodic else \
            min(max(i + (1 if c > lv[i] else -1), 0), len(lv) - 1)
        gap = abs(lv[j] - lv[i])
        gap = min(gap, period - gap) if periodic else gap
        if not np.isfinite(d[i]) or d[i] > 0.5 * gap:
            continue
        target[i] = c
        free[i] = False
        fixed[i] = True
    moved = int(fixed.sum() - (0 if periodic else 2))
    if not moved:
        return lv, 0
    # The lines between two fixed ones: their share of the width between the old pair, kept
    # between the new pair.
    k = len(lv)
    anchors = np.flatnonzero(fixed)
    C_old = cum(lv)
    C_new = C_old.copy()
    C_new[anchors] = cum(target[anchors])
    for a_i, b_i in zip(anchors, np.roll(anchors, -1) if periodic else anchors[1:]):
        if not periodic and b_i <= a_i:
            continue
        inner = (np.arange(a_i + 1, b_i) if b_i > a_i else
                 np.concatenate([np.arange(a_i + 1, k), np.arange(0, b_i)]))
        if not len(inner):
            continue
        oa, ob = C_old[a_i], C_old[b_i]
        na, nb = C_new[a_i], C_new[b_i]
        if b_i <= a_i:  # across the period's end
            ob, nb = ob + total, nb + total
        oi = C_old[inner] + np.where(inner < a_i, total, 0.0) if b_i <= a_i else C_old[inner]
        frac = (oi - oa) / max(ob - oa, 1e-300)
        C_new[inner] = na + frac * (nb - na)
    out = inv(C_new)
    out[anchors] = target[anchors]
    if periodic:
        out = np.sort(np.mod(out - lo, period) + lo)
    else:
        out[0], out[-1] = lv[0], lv[-1]
    return out, moved
