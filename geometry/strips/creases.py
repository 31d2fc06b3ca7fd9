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

from ..topology import edge_topology
from .frame import StripFrame

__all__ = ["sharp_edges", "crease_levels", "snap_levels", "straighten_creases"]

# An edge is sharp where its two faces' normals differ by more than this (a scan's noise and a
# smooth surface at the mesh's resolution stay far below it).
CREASE_ANGLE_DEG = 35.0
# A crease is a level of a family where it makes at least this share of the level's length.
CREASE_SHARE = 0.8
# A crease that drifts across a family's levels is straightened into one where it runs the whole
# leaf and, its level smoothed along the leaf, tilts from the leaves by at most this angle (the
# leaves then cross at up to that angle off square there); its edges may turn further where it
# rounds a corner (a plate's rim round a square hole turns 45 degrees from the leaves there).
DRIFT_MAX_ANGLE_DEG = 35.0
CHAIN_MAX_ANGLE_DEG = 50.0
GAP_VARIATION = 0.5  # edges whose distance apart varies more along the leaves are not straightened


def _edges_with_faces(F):
    """Interior edges of a manifold mesh with their two faces and the first face's corner, from
    :func:`geometry.topology.edge_topology` (``FE[f, k]``: the edge from corner ``k``)."""
    _, FE, counts = edge_topology(F)
    ids = FE.ravel()
    order = np.argsort(ids, kind="stable")
    twin = np.flatnonzero((ids[order][1:] == ids[order][:-1]) & (counts[ids[order][1:]] == 2))
    first, second = order[twin], order[twin + 1]
    return first // 3, first % 3, second // 3


def sharp_edges(V, F, angle_deg: float = CREASE_ANGLE_DEG):
    """The mesh's sharp edges: where the two faces' normals differ by more than ``angle_deg``.

    Returns
    -------
    face, corner : (e,) int
        Each edge as its first face and the corner it starts from (``F[face, corner]`` to
        ``F[face, (corner + 1) % 3]``), the face's own coordinates ``st[face]`` holding both ends.
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N /= np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)
    f1, c1, f2 = _edges_with_faces(F)
    sharp = np.einsum("ij,ij->i", N[f1], N[f2]) < np.cos(np.radians(angle_deg))
    return f1[sharp], c1[sharp]


def crease_levels(V, F, st, frame: StripFrame, axis: int, n_strips: int,
                  angle_deg: float = CREASE_ANGLE_DEG, share: float = CREASE_SHARE, sharp=None):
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
    sharp : tuple, optional
        :func:`sharp_edges`, computed once for several calls.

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
    f1, c1 = sharp_edges(V, F, angle_deg) if sharp is None else sharp
    if not len(f1):
        return np.zeros(0)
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


def straighten_creases(V, F, st, frame: StripFrame, axis: int, n_strips: int, bins: int = 128,
                       angle_deg: float = CREASE_ANGLE_DEG, sharp=None):
    """Reparametrise one family's coordinate so that the sharp edges along its leaves are levels.

    On a part that is not of revolution (a frame swept along a rounded square, a bracket) an edge
    runs along the leaves but drifts across their levels: no level follows it, and every strip
    beside it folds its rungs over it. Each edge that runs the whole length of the leaves, as a
    chain of sharp edges within ``CHAIN_MAX_ANGLE_DEG`` of them whose level along them tilts by at
    most ``DRIFT_MAX_ANGLE_DEG``, is taken to its mean level: the coordinate moves, along each leaf
    of the other family, piecewise linearly between the edges (the leaves cross at up to that
    angle off square there). Edges whose distance apart
    varies by more than half along the leaves (the strips between would be stretched or squeezed
    by as much) are left as they are. :func:`crease_levels` then finds them and the cut lines follow.

    Parameters
    ----------
    V, F, st, frame, axis, n_strips, angle_deg, sharp
        As for :func:`crease_levels`.
    bins : int
        Samples of each edge's level along the other coordinate.

    Returns
    -------
    st : (m, 3, 2) float
        A copy, the family's coordinate moved (unchanged where no edge qualifies).
    info : dict or None
        ``edges`` straightened, ``gap_variation`` (how much the strips between consecutive edges
        are stretched or squeezed), ``drift_strips`` (the greatest drift, in strips),
        ``max_tilt_deg``.
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    st = np.asarray(st, float)
    other = 1 - axis
    per_x = frame.periodic_t if axis == 1 else frame.periodic_s
    per_y = frame.periodic_s if axis == 1 else frame.periodic_t
    x_lo, x_hi = frame.t_range if axis == 1 else frame.s_range
    y_lo, y_hi = frame.s_range if axis == 1 else frame.t_range
    px, py = x_hi - x_lo, y_hi - y_lo
    step = px / max(int(n_strips), 1)
    f1, c1 = sharp_edges(V, F, angle_deg) if sharp is None else sharp
    a, b = F[f1, c1], F[f1, (c1 + 1) % 3]
    x0, x1 = st[f1, c1, axis], st[f1, (c1 + 1) % 3, axis]
    y0, y1 = st[f1, c1, other], st[f1, (c1 + 1) % 3, other]
    tilt = np.radians(DRIFT_MAX_ANGLE_DEG)
    # The coordinates run over [0, 1) a period: a unit of each is its period's conformal length.
    lx, ly = (abs(frame.e2), abs(frame.e1)) if axis == 1 else (abs(frame.e1), abs(frame.e2))
    ratio = lx / ly  # conformal slope per slope in the coordinates
    along = np.abs(x1 - x0) * ratio <= np.tan(np.radians(CHAIN_MAX_ANGLE_DEG)) * np.abs(y1 - y0) + 1e-12
    if not along.any():
        return st.copy(), None
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    a, b, x0, x1, y0, y1 = a[along], b[along], x0[along], x1[along], y0[along], y1[along]
    length = np.linalg.norm(V[b] - V[a], axis=1)
    n_v = len(V)
    _, comp = connected_components(coo_matrix((np.ones(len(a)), (a, b)), shape=(n_v, n_v)), directed=False)
    chain = comp[a]
    xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    if per_y:
        ym = np.mod(ym - y_lo, py) + y_lo
    centres = y_lo + (np.arange(bins) + 0.5) * py / bins
    edges_found = []
    # Only chains whose edges span most of the leaf between them (a scan's noise makes many short ones).
    reach = np.bincount(chain, np.abs(y1 - y0), n_v)
    order = np.argsort(chain, kind="stable")
    first = np.searchsorted(chain[order], np.arange(n_v + 1))
    for k in np.flatnonzero(reach >= 0.95 * py):
        e = order[first[k]:first[k + 1]]
        yb = np.clip(((ym[e] - y_lo) / py * bins).astype(np.int64), 0, bins - 1)
        hit = np.bincount(yb, length[e], bins) > 0  # the bins holding an edge's midpoint
        # The bins each edge spans (a long edge on a flat side spans many): along the whole leaf?
        lo_b = np.floor((np.minimum(y0[e], y1[e]) - y_lo) / py * bins).astype(np.int64)
        hi_b = np.floor((np.maximum(y0[e], y1[e]) - y_lo) / py * bins).astype(np.int64)
        cover = np.zeros(bins + 1)
        if per_y:
            span = np.minimum(hi_b - lo_b + 1, bins)
            starts = np.mod(lo_b, bins)
            ends = starts + span
            wrap = ends > bins
            np.add.at(cover, starts, 1)
            np.add.at(cover, np.minimum(ends, bins), -1)
            np.add.at(cover, np.zeros(int(wrap.sum()), np.int64), 1)
            np.add.at(cover, ends[wrap] - bins, -1)
        else:
            np.add.at(cover, np.clip(lo_b, 0, bins), 1)
            np.add.at(cover, np.clip(hi_b + 1, 0, bins), -1)
        if (np.cumsum(cover)[:bins] > 0).mean() < 0.95:  # not along the whole leaf
            continue
        ref = xm[e[np.argmax(length[e])]]
        dx = xm[e] - ref
        if per_x:
            dx = np.mod(dx + px / 2, px) - px / 2
        c = np.bincount(yb, dx * length[e], bins) / np.maximum(np.bincount(yb, length[e], bins), 1e-300)
        c = np.interp(centres, centres[hit], c[hit], period=py if per_y else None) + ref
        mean = float(np.mean(c))
        drift = float(np.abs(c - mean).max())
        slope = np.abs(np.diff(np.concatenate([c, c[:1]]) if per_y else c)) / (py / bins) * ratio
        if drift < 1e-6 * step or float(slope.max()) > np.tan(tilt):
            continue  # a level already (crease_levels takes it), or too steep to follow
        edges_found.append((mean, c, drift, float(np.degrees(np.arctan(slope.max())))))
    if not edges_found:
        return st.copy(), None
    edges_found.sort(key=lambda q: q[0])
    # Consecutive edges keep the strips between them within half their width again or less:
    # an edge that comes closer to the one before, or much farther, is left as it is.
    kept = []
    for q in edges_found:
        if kept:
            gap = q[1] - kept[-1][1]
            if gap.min() < 0.2 * step or np.abs(gap / gap.mean() - 1).max() > GAP_VARIATION:
                continue
        kept.append(q)
    while per_x and len(kept) > 1:
        gap = kept[0][1] + px - kept[-1][1]
        if gap.min() >= 0.2 * step and np.abs(gap / gap.mean() - 1).max() <= GAP_VARIATION:
            break
        kept = kept[:-1]
    if not per_x and kept:  # nor against the family's ends
        kept = [q for q in kept if (q[1] - x_lo).min() > 0.5 * step and (x_hi - q[1]).min() > 0.5 * step]
    if not kept:
        return st.copy(), None
    means = np.array([q[0] for q in kept])
    curves = np.stack([q[1] for q in kept])  # (K, bins)
    # How much the strips between consecutive edges are stretched or squeezed along the leaves.
    loop = np.concatenate([curves, curves[:1] + px]) if per_x else np.concatenate(
        [np.full((1, bins), x_lo), curves, np.full((1, bins), x_hi)])
    gaps = np.diff(loop, axis=0)
    variation = float(np.abs(gaps / gaps.mean(axis=1, keepdims=True) - 1).max())
    out = st.copy()
    x = st[:, :, axis].ravel()
    y = st[:, :, other].ravel()
    yy = np.mod(y - y_lo, py) + y_lo if per_y else y
    # Each edge's level at every corner's place along the leaf.
    at = np.stack([np.interp(yy, centres, cv, period=py if per_y else None) for cv in curves], axis=1)  # (p, K)
    src, dst = at, np.broadcast_to(means, at.shape)
    if per_x:  # the knots continued a period either way
        src = np.concatenate([src[:, -1:] - px, src, src[:, :1] + px], axis=1)
        dst = np.concatenate([dst[:, -1:] - px, dst, dst[:, :1] + px], axis=1)
        turns = np.floor((x - src[:, 1]) / px)  # x moved into the knots' period, then back
        xr = x - turns * px
    else:
        src = np.concatenate([np.full((len(x), 1), x_lo), src, np.full((len(x), 1), x_hi)], axis=1)
        dst = np.concatenate([np.full((len(x), 1), x_lo), dst, np.full((len(x), 1), x_hi)], axis=1)
        turns = np.zeros(len(x))
        xr = x
    j = np.clip((xr[:, None] >= src).sum(axis=1) - 1, 0, src.shape[1] - 2)
    r = np.arange(len(x))
    s0, s1, d0, d1 = src[r, j], src[r, j + 1], dst[r, j], dst[r, j + 1]
    lam = (xr - s0) / np.where(s1 > s0, s1 - s0, 1.0)
    out[:, :, axis] = (d0 + lam * (d1 - d0) + turns * px).reshape(st.shape[:2])
    return out, {"edges": len(kept), "gap_variation": round(variation, 3),
                 "drift_strips": round(max(q[2] for q in kept) / step, 3),
                 "max_tilt_deg": round(max(q[3] for q in kept), 2)}
