"""Closing the hole the quads leave around each zero of the form with the forking strips' caps."""
from __future__ import annotations

import numpy as np

__all__ = ["cap_forks"]


def _open_loops(C):
    """Loops of points around the holes the closed cells leave (each in the cells' direction).

    ``C : (c, 4)`` counter-clockwise cells. An edge used by one cell only bounds a hole; following
    those edges head to tail gives each hole's boundary. Points where the walk would branch (two
    holes touching) end the walk: such a loop is returned open and is not capped.
    """
    a = C.ravel()
    b = np.roll(C, -1, axis=1).ravel()
    P = int(C.max()) + 1
    key = np.minimum(a, b) * P + np.maximum(a, b)
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    once = cnt[inv] == 1
    nxt = {}
    branching = set()
    for x, y in zip(a[once].tolist(), b[once].tolist()):
        if x in nxt:
            branching.add(x)
        nxt[x] = y
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, x = [], start
        while x in nxt and x not in seen:
            seen.add(x)
            loop.append(x)
            x = nxt[x]
        if x == start and not branching.intersection(loop):
            loops.append(loop)
    return loops


def cap_forks(raw, C, kind, P, zeros):
    """Close the hole the quads leave around each zero with the fork's caps.

    Around a zero of the form the cell does not close: the closed cells leave a polygon of
    crossings (8 for a simple zero) whose sides are, in turn, the end rungs of h and of v strips.
    Fan it from the zero: triangle ``i`` joins side ``i`` and the zero. Each family takes every
    triangle once: a strip ending at side ``i`` gets triangle ``i`` and those of the other
    family's sides that follow it around the loop (usually one), as quads folded along the lines
    to the zero (the last one a triangle when the count is odd), added to its chain. So each
    family covers the hole by itself, the caps' corners are crossings and the zero (points of the
    surface), and the strips that fork there meet at the zero.

    Parameters
    ----------
    raw : list
        Chains as :func:`geometry.strips.assembly.assemble` takes them; their quads are
        ``P[C[cells]]`` (h: corners in cell order, v: rotated by one).
    C : (c, 4) int
        All cells (point ids); ``kind == 0`` marks the closed ones (the others are cut by a boundary).
    P : (p, 3) float
    zeros : (z, 3) float

    Returns
    -------
    raw : list
        The chains with their caps.
    capped : int
        Holes closed: loops around a zero whose every side is the end of a strip.
    """
    if len(zeros) == 0 or len(C) == 0:
        return raw, 0
    loops = _open_loops(C[kind == 0])
    rot = {"h": [0, 1, 2, 3], "v": [1, 2, 3, 0]}
    owner = {}  # frozenset rung -> (chain, at_end, bottom id, top id)
    for r, (fam, idx, Q3, quad_cell, cells, mid, starts, closed) in enumerate(raw):
        if closed or len(cells) == 0:
            continue
        first = C[cells[0]][rot[fam]]
        last = C[cells[-1]][rot[fam]]
        owner[frozenset((int(first[0]), int(first[3])))] = (r, False, int(first[0]), int(first[3]))
        owner[frozenset((int(last[1]), int(last[2])))] = (r, True, int(last[1]), int(last[2]))
    caps = {}  # chain -> {"start": quad, "end": quad}
    done = 0
    for loop in loops:
        k = len(loop)
        centre = P[loop].mean(axis=0)
        dz = np.linalg.norm(zeros - centre, axis=1)
        z = int(np.argmin(dz))
        side_len = float(np.mean(np.linalg.norm(P[loop] - P[np.roll(loop, -1)], axis=1)))
        reach = float(np.linalg.norm(P[loop] - zeros[z], axis=1).max())
        if dz[z] > 2 * side_len or reach > 4 * side_len or not 4 <= k <= 16:
            continue  # not a fork's hole (a boundary, or a hole around a hole of the surface)
        sides = [owner.get(frozenset((loop[i], loop[(i + 1) % k]))) for i in range(k)]
        if any(x is None for x in sides):
            continue
        fams = [raw[x[0]][0] for x in sides]
        if len(set(fams)) < 2:
            continue
        Z = zeros[z]
        for i, (r, at_end, bottom, top) in enumerate(sides):
            # The fan triangles this strip takes: its own, then those of the other family's sides
            # that follow it around the loop (up to the next side of its own family).
            run = 0
            while fams[(i + 1 + run) % k] != fams[i]:
                run += 1
            X = [P[loop[(i + 2 + j) % k]] for j in range(run)]
            if at_end:
                a_id, b_id = bottom, top
            else:  # built as the end of the chain turned half round, then turned back
                a_id, b_id = top, bottom
            forward = b_id == loop[(i + 1) % k]  # the fan goes on past the rung's top corner
            A, B = P[a_id], P[b_id]
            quads = []
            if forward:
                quads.append([A, Z, X[0] if X else Z, B])
                quads += [[Z, Z, X[j + 1], X[j]] for j in range(run - 1)]
            else:
                quads.append([A, X[0] if X else Z, Z, B])
                quads += [[X[j], X[j + 1], Z, Z] for j in range(run - 1)]
            quads = np.asarray(quads, float)
            d02 = np.full(len(quads), not forward)
            if not at_end:
                quads = quads[::-1][:, [2, 3, 0, 1]]
                d02 = d02[::-1]
            caps.setdefault(r, {})["end" if at_end else "start"] = (quads, d02)
        done += 1
    if not caps:
        return raw, 0
    out = []
    for r, item in enumerate(raw):
        if r not in caps:
            out.append(item + (None,))
            continue
        fam, idx, Q3, quad_cell, cells, mid, starts, closed = item
        c = caps[r]
        folds = np.full(len(Q3), -1, np.int8)  # -1: choose the fold; 0/1: the cap's fold
        if "start" in c:
            q, d = c["start"]
            Q3 = np.concatenate([q, Q3])
            quad_cell = np.concatenate([np.repeat(quad_cell[:1], len(q)), quad_cell])
            mid, starts = mid + len(q), starts + len(q)
            folds = np.concatenate([d.astype(np.int8), folds])
        if "end" in c:
            q, d = c["end"]
            Q3 = np.concatenate([Q3, q])
            quad_cell = np.concatenate([quad_cell, np.repeat(quad_cell[-1:], len(q))])
            folds = np.concatenate([folds, d.astype(np.int8)])
        out.append((fam, idx, Q3, quad_cell, cells, mid, starts, closed, folds))
    return out, done
