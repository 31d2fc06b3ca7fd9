"""Strips of a higher-genus surface: leaves traced across the cut, branching at the zeros.

On a surface of genus g >= 2 the holomorphic form has 2g - 2 zeros and its leaves need not close,
so the period-adapted frame of :mod:`geometry.strips.frame` does not exist. Here:

1. **Periods rounded to the strip spacing.** With cut-line spacings ``h_s`` (u) and ``h_t`` (v),
   the coordinates ``theta = (u / h_s, v / h_t)`` change across each cut edge by the period in
   those units. A correction ``w`` (as harmonic as possible: least Dirichlet energy on the mesh cut
   open, with the jumps across the cut as constraints) makes every jump an integer, so the integer
   levels of ``theta + w`` are closed cut lines on the surface. ``|w|`` is at most half a strip
   spacing spread over the surface; its largest slope is reported (it bends the leaves by that
   fraction of a strip width per strip width).
2. **Crossings** are the integer points of ``theta`` in each face, found once each (merged by
   position where they fall on edges).
3. **Leaves traced.** From every crossing, walkers follow the straight line to the next integer
   point east and north through the faces, across cut edges with the integer shift there, all
   walkers at once. They give each crossing its east and north neighbour.
4. **Cells** are the quads ``p, E p, N E p, N p`` that close (``E N p = N E p``). Around a zero
   the leaves fork and the cell around it does not close: there the strips **branch**. Each chain
   of cells along a family is one strip piece; a piece that ends at a fork carries the join label
   ``Zk`` of the zero it ends at, so the pieces that meet there can be found.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sps
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import InputError
from .crossings import bary2

__all__ = ["genus_grid", "independent_periods", "round_axis"]


def _halfedges(F, uv):
    """Neighbour face and frame shift (into the neighbour's frame) across each face edge."""
    m = len(F)
    a, b = F, np.roll(F, -1, axis=1)  # edge c of face f runs F[f, c] -> F[f, c + 1]
    n = int(F.max()) + 1
    code = (a * n + b).ravel()
    rev = (b * n + a).ravel()
    order = np.argsort(code)
    pos = np.searchsorted(code[order], rev)
    pos = np.minimum(pos, len(code) - 1)
    hit = code[order][pos] == rev
    opp = np.where(hit, order[pos], -1)  # half-edge index f * 3 + c of the opposite half-edge
    nbr = np.where(opp >= 0, opp // 3, -1).reshape(m, 3)
    # Shift: the neighbour's coordinate of vertex a minus ours.
    g, c2 = np.divmod(np.maximum(opp, 0), 3)
    uv_a_there = uv[g, (c2 + 1) % 3]  # in the opposite half-edge b -> a, a is its second vertex
    shift = np.where(opp >= 0, uv_a_there - uv.ravel(), 0).reshape(m, 3)
    return nbr, shift, opp.reshape(m, 3)


def _cotans(V, F):
    e0 = V[F[:, 2]] - V[F[:, 1]]
    e1 = V[F[:, 0]] - V[F[:, 2]]
    e2 = V[F[:, 1]] - V[F[:, 0]]
    cot = np.empty(F.shape)
    for c, (x, y) in enumerate(((-e2, e1), (-e0, e2), (-e1, e0))):  # angle at corner c
        cr = np.linalg.norm(np.cross(x, y), axis=1)
        cot[:, c] = (x * y).sum(axis=1) / np.maximum(cr, 1e-300)
    return cot


def independent_periods(periods, reach: int = 2):
    """Drop periods that are small integer combinations of the others (a Z-basis of the lattice
    they span, if the dependences are small), keeping the order.

    Rounding must respect the relations between periods, so only a basis is rounded.
    """
    P = [complex(p) for p in np.asarray(periods, complex).ravel() if abs(p) > 0]
    basis = []
    for p in P:
        if basis:
            k = len(basis)
            grids = np.meshgrid(*([np.arange(-reach, reach + 1)] * k), indexing="ij")
            N = np.stack([g.ravel() for g in grids], axis=1)
            if np.min(np.abs(N @ np.asarray(basis) - p)) < 1e-6 * max(1.0, abs(p)):
                continue
        basis.append(p)
    return np.asarray(basis, complex)


def _consistent_rounding(T, periods, reach: int = 2):
    """Integer jumps for the cut translations ``T`` (in strip units), consistent around the cut.

    Each translation is an integer combination of the periods; rounding the periods and recombining
    (rather than rounding each translation) keeps the jumps a cocycle, so the corrected coordinates
    exist. Combinations with coefficients up to ``reach`` are searched.
    """
    P = independent_periods(periods)
    k = len(P)
    grids = np.meshgrid(*([np.arange(-reach, reach + 1)] * k), indexing="ij")
    N = np.stack([g.ravel() for g in grids], axis=1)  # (c, k)
    vals = N @ P
    uniq, inv = np.unique(np.round(T.real, 6) + 1j * np.round(T.imag, 6), return_inverse=True)
    out = np.empty((len(uniq), 2))
    ra, rb = round_axis(P.real, P.imag)
    Pr = ra + 1j * rb
    scale = max(1.0, float(np.abs(P).max()))
    for i, t in enumerate(uniq):
        d = np.abs(vals - t)
        b = int(np.argmin(d))
        if d[b] > 1e-5 * scale:
            raise InputError("the cut translations are not small integer combinations of the periods",
                             hint="this map's cut graph is unusual; report the mesh")
        r = N[b] @ Pr
        out[i] = (r.real, r.imag)
    return out[inv]


def _round_periods(V, F, theta, nbr, shift, opp, periods=None):
    """Correction per corner making every jump of ``theta`` across the cut an integer."""
    m = len(F)
    cut = (nbr >= 0) & (np.abs(shift) > 1e-9 * max(1.0, float(np.abs(theta).max())))
    # Disk vertices: corners joined across edges that are not cut.
    rows, cols = [], []
    f, c = np.nonzero((nbr >= 0) & ~cut)
    h = opp[f, c]
    g, c2 = np.divmod(h, 3)
    # Our corner c (vertex a) matches their corner c2 + 1; our corner c + 1 (vertex b) their c2.
    rows += [f * 3 + c, f * 3 + (c + 1) % 3]
    cols += [g * 3 + (c2 + 1) % 3, g * 3 + c2]
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    G = sps.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * m, 3 * m))
    nd, dv = connected_components(G, directed=False)
    # Dirichlet energy on the disk mesh (cotangent weights, clipped at 0 for a positive system).
    cot = np.maximum(_cotans(V, F), 0) + 1e-8
    i = dv[(np.arange(m)[:, None] * 3 + np.array([1, 2, 0])[None]).ravel()]
    j = dv[(np.arange(m)[:, None] * 3 + np.array([2, 0, 1])[None]).ravel()]
    wgt = 0.5 * cot.ravel()
    L = sps.coo_matrix((np.concatenate([wgt, wgt, -wgt, -wgt]),
                        (np.concatenate([i, j, i, j]), np.concatenate([i, j, j, i]))), shape=(nd, nd)).tocsr()
    # Jump constraints at both ends of every cut half-edge: w(there) - w(here) = delta.
    f, c = np.nonzero(cut)
    h = opp[f, c]
    g, c2 = np.divmod(h, 3)
    here = np.concatenate([dv[f * 3 + c], dv[f * 3 + (c + 1) % 3]])
    there = np.concatenate([dv[g * 3 + (c2 + 1) % 3], dv[g * 3 + c2]])
    T = np.concatenate([shift[f, c], shift[f, c]])
    Tr = np.stack([T.real, T.imag], axis=1)
    if periods is None:
        delta = np.round(Tr) - Tr
    else:
        delta = _consistent_rounding(T, periods) - Tr
    k = len(here)
    C = sps.coo_matrix((np.concatenate([np.ones(k), -np.ones(k)]),
                        (np.concatenate([np.arange(k)] * 2), np.concatenate([there, here]))), shape=(k, nd)).tocsr()
    mu = 1e4 * float(np.mean(wgt))
    A = (L + mu * (C.T @ C) + 1e-9 * mu * sps.identity(nd)).tocsc()
    from scipy.sparse.linalg import splu
    lu = splu(A)
    w = np.stack([lu.solve(mu * (C.T @ delta[:, d])) for d in range(2)], axis=1)
    w -= w.mean(axis=0)
    corr = w[dv].reshape(m, 3, 2)
    return corr[..., 0] + 1j * corr[..., 1], float(np.abs(delta).max()) if k else 0.0


def genus_grid(V, F, uv, h_s, h_t, periods=None, *, max_steps: int = 4000):
    """Crossings, their east/north neighbours and the closing cells of a higher-genus map.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    uv : (m, 3) complex
        The conformal coordinates per face corner (the mesh cut open to a disk).
    h_s, h_t : float
        Cut-line spacing in ``u`` (v strips) and in ``v`` (h strips).
    periods : (k,) complex, optional
        The map's periods (every cut translation is an integer combination of them): rounded
        consistently. Without them each translation is rounded alone.

    Returns
    -------
    dict with ``points (P, 3)``, ``east (P,)``, ``north (P,)`` (neighbour point ids, -1 none),
    ``cells (C, 4)`` (point ids ``p, E p, N E p, N p``, counter-clockwise), ``kind (C,)`` (0: a
    closed cell of four crossings; 1-4: a cell cut by the boundary at its top, bottom, right, left,
    two of its corners where cut lines reach the boundary), ``cell_label (C, 2)`` (the integer
    coordinates of each cell's south-west corner in some face's frame), ``crossings`` (the points
    past this index are boundary points), ``boundary_edge (P - crossings, 2)`` (the mesh edge,
    as two vertex ids, each boundary point lies on), ``labels (crossings, 2)``, ``theta (m, 3) complex`` (the rounded
    coordinates), ``rounding`` (largest period change, in strip spacings), ``slope`` (largest slope
    of the correction).
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    theta0 = uv.real / h_s + 1j * uv.imag / h_t
    nbr, shift0, opp = _halfedges(F, theta0)
    per = None if periods is None else np.asarray(periods).real / h_s + 1j * np.asarray(periods).imag / h_t
    corr, rounding = _round_periods(V, F, theta0, nbr, shift0, opp, per)
    theta = theta0 + corr
    _, shift, _ = _halfedges(F, theta)
    shift = np.round(shift.real) + 1j * np.round(shift.imag)  # integers now (up to rounding)
    X = np.stack([theta.real, theta.imag], axis=-1)  # (m, 3, 2)
    slope = _slope(V, F, corr)
    # Integer points in every face.
    eps = 1e-9
    lo = np.floor(X.min(axis=1) - eps).astype(np.int64) + 1
    hi = np.floor(X.max(axis=1) + eps).astype(np.int64)
    ns = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
    nt = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    cnt = ns * nt
    f = np.repeat(np.arange(len(F)), cnt)
    r = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    gi = lo[f, 0] + r // np.maximum(nt[f], 1)
    gj = lo[f, 1] + r % np.maximum(nt[f], 1)
    lam = _bary(np.stack([gi, gj], axis=1).astype(float), X[f])
    keep = lam.min(axis=1) >= -1e-9
    f, gi, gj, lam = f[keep], gi[keep], gj[keep], np.clip(lam[keep], 0, 1)
    lam /= lam.sum(axis=1, keepdims=True)
    P3 = np.einsum("pc,pcd->pd", lam, V[F[f]])
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    # One point per position (points on edges and vertices are found in several faces).
    tree = cKDTree(P3)
    pairs = tree.query_pairs(1e-9 * diag, output_type="ndarray")
    G = sps.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(P3), len(P3)))
    _, rep = connected_components(G, directed=False)
    _, first, group = np.unique(rep, return_index=True, return_inverse=True)
    points = P3[first]
    ptree = cKDTree(points)
    G2 = np.stack([gi, gj], axis=1)
    nbrs, hits, hedge = {}, {}, {}
    for name, d in (("east", np.array([1.0, 0.0])), ("north", np.array([0.0, 1.0])),
                    ("west", np.array([-1.0, 0.0])), ("south", np.array([0.0, -1.0]))):
        # Start each walk in a face the line enters (a crossing on an edge or a vertex is in
        # several faces; the walk must begin in one it goes into).
        inward = _bary(G2 + 1e-7 * d, X[f]).min(axis=1) >= -1e-12
        order = np.lexsort((~inward, group))
        pick = order[np.unique(group[order], return_index=True)[1]]
        nbrs[name], hits[name], hedge[name] = _walk(V, F, X, nbr, shift, opp, f[pick], G2[pick], d, ptree, diag, max_steps)
    # A walk that runs along the boundary (a crossing on a boundary that is itself a cut line) can
    # leave the surface at its first step; the walk back from its neighbour finds the link then.
    for fwd, back in (("east", "west"), ("north", "south")):
        b = nbrs[back]
        inv = np.full(len(b), -1, np.int64)
        inv[b[b >= 0]] = np.nonzero(b >= 0)[0]
        miss = (nbrs[fwd] < 0) & (inv >= 0)
        nbrs[fwd] = np.where(miss, inv, nbrs[fwd])
        hits[fwd][miss] = np.nan  # that walk did not leave the surface after all
    # Two neighbours on a boundary that is a cut line, with both walks between them lost along
    # it: the link is the fourth side of the cell whose other three are found.
    eb = np.zeros(len(f), bool)  # candidates on a boundary edge of their face
    for c in range(3):
        eb |= (lam[:, c] <= 1e-9) & (nbr[f, (c + 1) % 3] < 0)
    on_b = np.zeros(len(points), bool)
    on_b[group[eb]] = True
    for fwd, side in (("east", "north"), ("north", "east")):
        a, b = nbrs[fwd], nbrs[side]
        inv_b = np.full(len(b), -1, np.int64)
        inv_b[b[b >= 0]] = np.nonzero(b >= 0)[0]
        inv_a = np.full(len(a), -1, np.int64)
        inv_a[a[a >= 0]] = np.nonzero(a >= 0)[0]
        for x in np.nonzero((a < 0) & on_b)[0].tolist():
            cand = -1
            s_ = b[x]  # x at the cell's bottom: x -> side -> fwd -> back along side
            if s_ >= 0 and a[s_] >= 0:
                cand = inv_b[a[s_]]
            p_ = inv_b[x]  # x at its top: back along side -> fwd -> side
            if cand < 0 and p_ >= 0 and a[p_] >= 0:
                cand = b[a[p_]]
            if cand >= 0 and cand != x and on_b[cand] and inv_a[cand] < 0:
                a[x] = cand
                inv_a[cand] = x
                hits[fwd][x] = np.nan
    east, north = nbrs["east"], nbrs["north"]
    labels = G2[first]
    p = np.arange(len(points))
    q = east
    s = north
    ok = (q >= 0) & (s >= 0)
    r1 = np.where(ok, north[np.maximum(q, 0)], -1)
    r2 = np.where(ok, east[np.maximum(s, 0)], -1)
    closes = ok & (r1 >= 0) & (r1 == r2)
    cells = np.stack([p, q, r1, s], axis=1)[closes]
    distinct = np.array([len(set(c)) == 4 for c in cells.tolist()], bool) if len(cells) else np.zeros(0, bool)
    cells = cells[distinct]
    cell_label = labels[cells[:, 0]]
    kind = np.zeros(len(cells), np.int64)
    # Cells cut by the boundary (a leaf of one family): two crossings and the two points where the
    # other family's cut lines reach the boundary.
    extra, extra_edge, partial, plabel, pkind = [], [], [], [], []
    base = len(points)
    hid = {}
    nxt_id = base
    for step in ("north", "south", "east", "west"):  # one point per walk that reached the boundary
        ok_b = np.isfinite(hits[step][:, 0])
        hid[step] = np.full(len(p), -1)
        hid[step][ok_b] = nxt_id + np.arange(ok_b.sum())
        nxt_id += int(ok_b.sum())
        extra.append(hits[step][ok_b])
        extra_edge.append(hedge[step][ok_b])
    for kname, (walk, step, side) in {"top": ("east", "north", 1), "bottom": ("east", "south", 2),
                                      "right": ("north", "east", 3), "left": ("north", "west", 4)}.items():
        a = p[(nbrs[walk] >= 0) & (hid[step] >= 0)]
        b = nbrs[walk][a]
        a, b = a[hid[step][b] >= 0], b[hid[step][b] >= 0]
        if len(a) == 0:
            continue
        ia, ib = hid[step][a], hid[step][b]
        if kname == "top":
            quad = np.stack([a, b, ib, ia], 1)
            lab = labels[a]
        elif kname == "bottom":
            quad = np.stack([ia, ib, b, a], 1)
            lab = labels[a] - [0, 1]
        elif kname == "right":
            quad = np.stack([a, ia, ib, b], 1)
            lab = labels[a]
        else:
            quad = np.stack([ia, a, b, ib], 1)
            lab = labels[a] - [1, 0]
        partial.append(quad)
        plabel.append(lab)
        pkind.append(np.full(len(quad), side))
    points = np.concatenate([points] + extra)
    if partial:
        cells = np.concatenate([cells] + partial)
        cell_label = np.concatenate([cell_label] + plabel)
        kind = np.concatenate([kind] + pkind)
    return {"points": points, "east": east, "north": north, "cells": cells, "theta": theta,
            "labels": labels, "cell_label": cell_label, "kind": kind, "crossings": base,
            "boundary_edge": np.concatenate(extra_edge).reshape(-1, 2),
            "rounding": rounding, "slope": slope}


def _slope(V, F, corr):
    """Largest gradient of the correction per face (in strip spacings per unit of the mesh)."""
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    d1 = corr[:, 1] - corr[:, 0]
    d2 = corr[:, 2] - corr[:, 0]
    area2 = np.linalg.norm(np.cross(e1, e2), axis=1)
    g = (np.abs(d1) + np.abs(d2)) / np.maximum(np.sqrt(area2), 1e-300)
    return float(np.percentile(g, 99)) if len(g) else 0.0


def _bary(p, tri):
    """Barycentric coordinates of 2D points ``p`` (k, 2) in triangles ``tri`` (k, 3, 2)."""
    return bary2(p, tri[:, 0], tri[:, 1], tri[:, 2])


def _walk(V, F, X, nbr, shift, opp, face, start, d, ptree, diag, max_steps):
    """Follow the straight line ``start -> start + d`` (face frames) from every start.

    Returns the point id where each ends (-1: it left the surface across a boundary or got lost)
    and, for walks that left across the boundary, the 3D point where they did (NaN otherwise).
    """
    n = len(face)
    cur = face.copy()
    x0 = start.astype(float).copy()  # start and target in the current face's frame
    s_prev = np.zeros(n)
    came = np.full(n, -1)  # the edge of the current face the walker came in through
    active = np.ones(n, bool)
    result = np.full(n, -1, np.int64)
    hits = np.full((n, 3), np.nan)  # where a walk leaves the surface across its boundary
    hit_edge = np.full((n, 2), -1, np.int64)  # the boundary edge it leaves across (mesh vertices)
    sh = np.stack([shift.real, shift.imag], axis=-1)  # (m, 3, 2)
    for _ in range(max_steps):
        idx = np.nonzero(active)[0]
        if len(idx) == 0:
            break
        f = cur[idx]
        tgt = x0[idx] + d
        tri = X[f]
        lam = _bary(tgt, tri)
        done = lam.min(axis=1) >= -1e-9
        if done.any():
            k = idx[done]
            l = np.clip(lam[done], 0, 1)
            l /= l.sum(axis=1, keepdims=True)
            P = np.einsum("pc,pcd->pd", l, V[F[cur[k]]])
            dist, pid = ptree.query(P)
            result[k] = np.where(dist < 1e-6 * diag, pid, -1)
            active[k] = False
        go = ~done
        if not go.any():
            continue
        k = idx[go]
        tri = tri[go]
        x = x0[k]
        # Exit edge: the edge c (vertices c, c + 1) the ray x + s d crosses at the smallest s > s_prev.
        best_s = np.full(len(k), np.inf)
        best_c = np.full(len(k), -1)
        for c in range(3):
            a = tri[:, c]
            e = tri[:, (c + 1) % 3] - a
            den = d[0] * e[:, 1] - d[1] * e[:, 0]
            ax = a - x
            with np.errstate(divide="ignore", invalid="ignore"):
                s = (ax[:, 0] * e[:, 1] - ax[:, 1] * e[:, 0]) / den
                rr = (ax[:, 0] * d[1] - ax[:, 1] * d[0]) / den
            # The shifts are integers to about 1e-6 of the coordinates: tolerate that much.
            valid = (np.abs(den) > 1e-300) & (rr >= -1e-6) & (rr <= 1 + 1e-6) & (s > s_prev[k] - 1e-6) \
                & (came[k] != c) & ~((came[k] < 0) & (s <= 1e-12))
            better = valid & (s < best_s)
            best_s = np.where(better, s, best_s)
            best_c = np.where(better, c, best_c)
        lost = best_c < 0
        if lost.any():
            active[k[lost]] = False
        k, best_c, best_s = k[~lost], best_c[~lost], best_s[~lost]
        g = nbr[cur[k], best_c]
        off = g < 0  # the boundary
        if off.any():
            ko = k[off]
            xb = x0[ko] + best_s[off][:, None] * d
            lb = np.clip(_bary(xb, X[cur[ko]]), 0, 1)
            lb /= lb.sum(axis=1, keepdims=True)
            hits[ko] = np.einsum("pc,pcd->pd", lb, V[F[cur[ko]]])
            bc = best_c[off]
            hit_edge[ko] = np.stack([F[cur[ko], bc], F[cur[ko], (bc + 1) % 3]], axis=1)
        active[k[off]] = False
        k, best_c, best_s, g = k[~off], best_c[~off], best_s[~off], g[~off]
        x0[k] += sh[cur[k], best_c]
        s_prev[k] = best_s
        came[k] = opp[cur[k], best_c] % 3
        cur[k] = g
    return result, hits, hit_edge


def round_axis(a, b, ratio: float = 0.1):
    """Round periods in cell units; a period within ``ratio`` of an axis is put on it.

    A period of ``(18.2, 0.8)`` cells rounded to ``(18, 1)`` makes the leaves along it spiral
    through every strip before closing (one endless strip); ``(18, 0)`` closes them after one turn,
    for a correction of 0.8 cells spread over 18.
    """
    ra, rb = np.round(a), np.round(b)
    ra = np.where(np.abs(a) < ratio * np.abs(b), 0.0, ra)
    rb = np.where(np.abs(b) < ratio * np.abs(a), 0.0, rb)
    return ra, rb
