"""Boundary cells that follow the boundary curve instead of cutting it off by a chord."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..mesh_distance import MeshDistance
from .quads import fold_diagonal, quad_triangles

__all__ = ["boundary_fills", "fill_boundary"]


def _boundary_loops(F):
    """Boundary half-edges ``u -> w`` (the surface on their left) as loops: ``(next, pos, loops)``
    with ``next[u] = w``, ``pos[u] = (loop, index of u in it)``."""
    a = F.ravel()
    b = np.roll(F, -1, axis=1).ravel()
    n = int(F.max()) + 1
    code, rev = a * n + b, b * n + a
    srt = np.sort(code)
    pos_ = np.clip(np.searchsorted(srt, rev), 0, len(srt) - 1)
    once = srt[pos_] != rev
    nxt = dict(zip(a[once].tolist(), b[once].tolist()))
    pos, loops = {}, []
    for start in nxt:
        if start in pos:
            continue
        loop, x = [], start
        while x in nxt and x not in pos:
            pos[x] = (len(loops), len(loop))
            loop.append(x)
            x = nxt[x]
        loops.append(loop)
    return nxt, pos, loops


def boundary_fills(C, kind, P, base, bedge, V, F, zeros):
    """Polygons closing each boundary cell up to the boundary curve itself.

    A boundary cell has two crossings and two points where cut lines reach the boundary; the quad
    through them cuts off the boundary between those two points by a chord (a whole corner, where
    the boundary turns). Its polygon follows the mesh boundary instead: ``x1, x2, h2``, the
    boundary vertices from ``h2`` on to ``h1``, ``h1`` (counter-clockwise). Where the next
    boundary point after ``h2`` is not ``h1`` (the chord joins two boundaries across a zero whose
    neighbourhood reaches them), the polygon goes from ``h2`` to the middle of the boundary up to
    the next point, across to the zero and from the middle of the boundary before ``h1``: the cell
    on the other side takes the rest, so the two cover the zero's neighbourhood between them.

    Returns
    -------
    fills : dict
        Cell index -> ``(keys, coords)``: the polygon's vertices as hashable keys (``("p", id)``
        points of ``P``, ``("m", v)`` mesh vertices, ``("z", k)`` zeros) and their positions.
    zero_fills : int
        How many of them go round a zero.
    """
    if len(bedge) == 0 or not np.any(kind > 0):
        return {}, 0
    nxt, pos, loops = _boundary_loops(F)
    used = np.unique(C[kind > 0])
    used = used[used >= base]
    on_edge = {j: tuple(int(x) for x in bedge[j - base]) for j in used.tolist()}
    # Crossings on the boundary (where the boundary is itself a cut line): their cells' sides
    # there are chords of the boundary too.
    eu = np.fromiter(nxt.keys(), np.int64, len(nxt))
    ew = np.fromiter(nxt.values(), np.int64, len(nxt))
    cand = np.unique(C)
    cand = cand[cand < base]
    if len(eu) and len(cand):
        elen = np.linalg.norm(V[ew] - V[eu], axis=1)
        etree = cKDTree(0.5 * (V[eu] + V[ew]))
        d0, _ = etree.query(P[cand])
        cand = cand[d0 <= elen.max()]
        if len(cand):
            _, ei = etree.query(P[cand], k=min(4, len(eu)))
            ei = ei.reshape(len(cand), -1)
            for col in range(ei.shape[1]):
                e = ei[:, col]
                x0, ed = V[eu[e]], V[ew[e]] - V[eu[e]]
                u = np.clip(np.einsum("ij,ij->i", P[cand] - x0, ed) / np.maximum(elen[e] ** 2, 1e-300), 0, 1)
                dd = np.linalg.norm(P[cand] - x0 - u[:, None] * ed, axis=1)
                for j, k in zip(cand[dd <= 1e-7 * elen[e]].tolist(), e[dd <= 1e-7 * elen[e]].tolist()):
                    on_edge.setdefault(j, (int(eu[k]), int(ew[k])))
    where = {}
    for j, (u, w) in on_edge.items():
        if nxt.get(u) != w:
            if nxt.get(w) != u:
                continue
            u, w = w, u
        L = float(np.linalg.norm(V[w] - V[u]))
        t = float(np.linalg.norm(P[j] - V[u])) / max(L, 1e-300)
        lp, i = pos[u]
        where[j] = (lp, i, t)
    order = sorted(where, key=lambda j: where[j])
    nxt_hit, prv_hit = {}, {}
    by_loop = {}
    for j in order:
        by_loop.setdefault(where[j][0], []).append(j)
    for hs in by_loop.values():
        for i, j in enumerate(hs):
            nxt_hit[j] = hs[(i + 1) % len(hs)]
            prv_hit[j] = hs[i - 1]

    def arc(j, k):  # mesh boundary vertices strictly between hits j and k, going forward
        lp, ij, tj = where[j]
        _, ik, tk = where[k]
        loop = loops[lp]
        n = len(loop)
        cnt = (ik - ij) % n
        if cnt == 0 and tk <= tj:
            cnt = n
        return [loop[(ij + 1 + r) % n] for r in range(cnt)]

    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    ftree = cKDTree(V[F].mean(axis=1))
    surface = MeshDistance(V, F)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    fills, n_zero = {}, 0
    for c in range(len(C)):
        ids = C[c].tolist()
        if kind[c] > 0:
            cross = [i < base for i in ids]
            r = next((r for r in range(4) if cross[r] and cross[(r + 1) % 4]
                      and not cross[(r + 2) % 4] and not cross[(r + 3) % 4]), None)
        else:  # a closed cell with a side on the boundary
            r = next((r for r in range(4) if ids[(r + 2) % 4] in where and ids[(r + 3) % 4] in where
                      and nxt_hit[ids[(r + 2) % 4]] == ids[(r + 3) % 4]), None)
        if r is None:
            continue
        x1, x2, h2, h1 = (ids[(r + i) % 4] for i in range(4))
        if h1 not in where or h2 not in where:
            continue
        chord = float(np.linalg.norm(P[h2] - P[h1]))
        keys = [("p", x1), ("p", x2), ("p", h2)]
        if nxt_hit[h2] == h1:
            a = arc(h2, h1)
            if not a:
                continue  # the chord is the boundary
            keys += [("m", v) for v in a]
            pts = np.concatenate([P[[h2]], V[a], P[[h1]]])
            if np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() > 2.5 * max(chord, 1e-300):
                continue  # not the boundary between them (the arc runs round the surface)
        elif len(zeros) and kind[c] > 0 and prv_hit[h1] != h2:
            mid = 0.5 * (P[h1] + P[h2])
            dz = np.linalg.norm(zeros - mid, axis=1)
            z = int(np.argmin(dz))
            a1, a2 = arc(h2, nxt_hit[h2]), arc(prv_hit[h1], h1)
            if dz[z] > chord or not a1 or not a2:
                continue
            keys += [("m", v) for v in a1[:len(a1) // 2 + 1]] + [("z", z)]
            keys += [("m", v) for v in a2[len(a2) // 2:]]
        else:
            continue
        keys.append(("p", h1))
        X = np.asarray([P[k] if t == "p" else (V[k] if t == "m" else zeros[k]) for t, k in keys])
        # The fan from x1 (or else from x2) must turn one way on the surface (no triangle folded
        # over another).
        for keys_, X_ in ((keys, X), (keys[1:] + keys[:1], np.roll(X, -1, axis=0))):
            A, B = X_[1:-1], X_[2:]
            tn = np.cross(A - X_[0], B - X_[0])
            ref = fn[ftree.query((X_[0] + A + B) / 3)[1]]
            ok = (np.einsum("ij,ij->i", tn, ref) > 0) & (np.linalg.norm(tn, axis=1) > 1e-9 * chord * chord)
            if ok.all():
                # Not farther from the surface than the quad it replaces (a fan across a curved
                # cell spans more of the curve than the quad's fold triangles), or than 0.5% of
                # the diagonal.
                Q = P[[x1, x2, h2, h1]][None]
                T = quad_triangles(Q, fold_diagonal(Q))[0]
                old = surface(np.concatenate([T.mean(axis=1), 0.5 * (Q[0] + np.roll(Q[0], -1, axis=0))])).max()
                new = surface(np.concatenate([(X_[0] + A + B) / 3, 0.5 * (X_[0] + X_[1:])])).max()
                if new <= max(old, 5e-3 * diag):
                    fills[c] = (keys_, X_, {("p", x1), ("p", x2)})
                break
        else:
            continue
        n_zero += any(t == "z" for t, _ in keys)
    return fills, int(n_zero)


def _fill_chain(quad_keys, keys, X, mark_side):
    """The quads of a strip through a filled boundary cell: the fan of its polygon ``keys`` from
    ``keys[0]``, entered by the same rung as the cell's quad and left by the same (or, where the
    strip ends at the boundary, by a boundary edge). ``quad_keys``: the keys of the cell's quad
    corners in the strip's order. Returns ``(quads (k, 4, 3), index of the quad holding the
    triangle with the side mark_side)`` or None where the strip does not run through the cell so."""
    tris = [(keys[0], keys[t + 1], keys[t + 2]) for t in range(len(keys) - 2)]
    last = len(tris) - 1
    pos = {k: X[i] for i, k in enumerate(keys)}
    k0, k1, k2, k3 = quad_keys

    def find(side):
        return [i for i, t in enumerate(tris) if side <= set(t)]

    ie, ix = find({k0, k3}), find({k1, k2})
    rev = False
    exit_ = (k1, k2)
    if ie and ie[0] in (0, last):
        seq = tris if ie[0] == 0 else tris[::-1]
        if not ix:
            exit_ = None  # the strip ends at the boundary here
        elif ix[-1 if ie[0] == 0 else 0] != (last if ie[0] == 0 else 0):
            return None
    elif ix and not ie and ix[0] in (0, last):  # the strip starts at the boundary here
        seq = tris if ix[0] == 0 else tris[::-1]
        rev, exit_ = True, None
        k0, k3 = k2, k1
    else:
        return None
    mark_tri = tris[find(mark_side)[0]] if find(mark_side) else tris[0]
    bottom, top = k0, k3
    quads, mark = [], 0
    for i, tri in enumerate(seq):
        third = [k for k in tri if k not in (bottom, top)]
        if len(third) != 1 or bottom not in tri or top not in tri:
            return None
        w = third[0]
        nxt = set(seq[i + 1]) if i + 1 < len(seq) else (set(exit_) if exit_ is not None else {bottom, w})
        if tri == mark_tri:
            mark = len(quads)
        if bottom in nxt and w in nxt:
            quads.append([bottom, bottom, w, top])
            top = w
        elif top in nxt and w in nxt:
            quads.append([bottom, w, top, top])
            bottom = w
        else:
            return None
    if exit_ is not None and (bottom, top) != exit_:
        return None
    Q = np.asarray([[pos[k] for k in q] for q in quads], float)
    # Each quad is a triangle with two equal corners: fold it so that the other half is the empty
    # one (0 == 1 along 0-2, 2 == 3 along 1-3), as the fork caps do.
    d02 = np.asarray([q[0] == q[1] for q in quads], np.int8)
    if rev:
        Q = Q[::-1][:, [2, 3, 0, 1]]
        d02 = 1 - d02[::-1]
        mark = len(Q) - 1 - mark
    return Q, mark, d02


def fill_boundary(raw, C, fills):
    """Replace every filled boundary cell's quad in the chains by the fan of its polygon."""
    if not fills:
        return raw, 0
    rot = {"h": [0, 1, 2, 3], "v": [1, 2, 3, 0]}
    out, n = [], 0
    for item in raw:
        fam, idx, Q3, quad_cell, cells, mid, starts, closed = item[:8]
        folds = item[8] if len(item) > 8 and item[8] is not None else np.full(len(Q3), -1, np.int8)
        hit = [i for i, c in enumerate(cells.tolist()) if c in fills]
        if not hit:
            out.append(item)
            continue
        ends = np.append(starts[1:], len(Q3))
        parts_q, parts_c, parts_f = [], [], []
        new_mid, new_starts = mid.copy(), starts.copy()
        at = 0
        prev = 0
        for i in range(len(cells)):
            a, b = int(starts[i]), int(ends[i])
            seg = None
            if cells[i] in fills and b - a == 1:
                keys, X, side = fills[cells[i]]
                qk = [("p", int(x)) for x in C[cells[i]][rot[fam]]]
                seg = _fill_chain(qk, keys, X, side) if i > 0 or starts[0] == 0 else None
            if i == 0:
                a = 0  # quads before the first cell (a cap) stay with it
            if seg is None:
                parts_q.append(Q3[a:b])
                parts_c.append(quad_cell[a:b])
                parts_f.append(folds[a:b])
                new_starts[i] = at + (int(starts[i]) - a)
                new_mid[i] = at + (int(mid[i]) - a)
                at += b - a
            else:
                q, mk, d02 = seg
                parts_q.append(q)
                parts_c.append(np.full(len(q), cells[i]))
                parts_f.append(d02)
                new_starts[i] = at
                new_mid[i] = at + mk
                at += len(q)
                n += 1
        Q3n = np.concatenate(parts_q)
        out.append((fam, idx, Q3n, np.concatenate(parts_c), cells, new_mid, new_starts, closed,
                    np.concatenate(parts_f)))
    return out, n
