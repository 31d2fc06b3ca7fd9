"""Over and under: a plain weave of the two strip families.

In a plain weave every strip goes alternately over and under the strips it crosses. Each crossing
cell is shared by one h strip and one v strip, so one bit per cell says which is on top; along every
strip consecutive cells must differ. That is a 2-colouring of the graph whose nodes are the cells and
whose edges join consecutive cells of a strip. It exists exactly when the graph has no odd cycle.
Closed strips are where odd cycles come from (a loop crossing an odd number of strips), so the
colouring is made on the graph without the seam edges of closed strips (where they are cut open
for flattening), and any conflict lands on a seam: there the strip passes over (or under) two
crossings in a row, a "float" of two, which holds the weave as well as any other crossing and is
marked on both ends of the opened strip.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components

__all__ = ["plain_weave", "crossing_marks"]


def plain_weave(n_cells: int, chains, closed, init=None):
    """Assign over/under to every crossing cell.

    Parameters
    ----------
    n_cells : int
    chains : list of (n,) int
        The cells of each strip (both families), in order along the strip.
    closed : list of bool
        Whether each strip is a closed loop (its last cell touches its first across the seam).
    init : (n_cells,) bool, optional
        A colouring to start from instead of the breadth-first one (e.g. the parity of the cells'
        labels, whose conflicts lie along the cut graph).

    Returns
    -------
    colour : (n_cells,) bool
        True where the h strip lies over the v strip.
    conflicts : list of (strip_index, cell_a, cell_b)
        Consecutive cells of a strip that got the same colour (a float of two).
    odd_cycles : list of int
        Strips whose closed loop crosses an odd number of cells (no alternation can close there).
    """
    a, b = [], []
    for cells in chains:
        cells = np.asarray(cells, np.int64)
        a.append(cells[:-1])
        b.append(cells[1:])
    a = np.concatenate(a) if a else np.zeros(0, np.int64)
    b = np.concatenate(b) if b else np.zeros(0, np.int64)
    _, comp = connected_components(coo_matrix((np.ones(len(a)), (a, b)), shape=(n_cells, n_cells)),
                                       directed=False)
    # One breadth-first search from an extra node joined to each component's first cell: its
    # depth less one is the distance from that cell, the same as a search per component.
    _, roots = np.unique(comp, return_index=True)
    top = n_cells
    G = coo_matrix((np.ones(len(a) + len(roots)), (np.concatenate([a, np.full(len(roots), top)]),
                                                  np.concatenate([b, roots]))),
                   shape=(n_cells + 1, n_cells + 1)).tocsr()
    _, pred = breadth_first_order(G + G.T, top, directed=False, return_predecessors=True)
    colour = _depth_parity(pred[:n_cells], top) if init is None else np.asarray(init, bool).copy()
    colour = _improve(colour, chains, closed)
    odd = [i for i, cells in enumerate(chains) if closed[i] and len(cells) > 1 and len(cells) % 2 == 1]
    pairs = [np.stack([np.asarray(cells[:-1], np.int64), np.asarray(cells[1:], np.int64)], 1)
             for cells in chains]
    pairs = [np.concatenate([p, [[cells[-1], cells[0]]]]) if closed[i] and len(cells) > 1 else p
             for i, (p, cells) in enumerate(zip(pairs, chains))]
    strip = np.repeat(np.arange(len(pairs)), [len(p) for p in pairs])
    xy = np.concatenate(pairs).astype(np.int64) if pairs else np.zeros((0, 2), np.int64)
    bad = np.flatnonzero(colour[xy[:, 0]] == colour[xy[:, 1]]) if len(xy) else np.zeros(0, np.int64)
    conflicts = [(int(strip[k]), int(xy[k, 0]), int(xy[k, 1])) for k in bad]
    return colour, conflicts, odd


def _depth_parity(pred, top):
    """Whether each node lies an even number of steps below the top of its search tree, by pointer
    jumping (``pred``: each node's predecessor, ``top`` for the roots under the extra node)."""
    up = np.where(pred == top, -1, pred).astype(np.int64)  # -1 above a component's root
    odd = up >= 0  # parity of the steps from each node to ``up``
    while (up >= 0).any():
        has = up >= 0
        nxt, par = up.copy(), odd.copy()
        nxt[has], par[has] = up[up[has]], odd[has] ^ odd[up[has]]
        up, odd = nxt, par
    return ~odd


def crossing_marks(cells, at3d, at2d, partner_ids, over):
    """The crossing marks of one strip: where each partner strip crosses it.

    The marks of a crossing cell are placed by :func:`geometry.strips.marks.meeting_marks`: where
    the surface's normal through the crossing's surface point pierces each strip, so the h strip's
    and the v strip's marks stand one over the other and, carried back to the mesh, land together.

    Parameters
    ----------
    cells : (n,) int
        The strip's crossing cells.
    at3d : (n, 3) float
        The marks on the strip in 3D.
    at2d : (n, 2) float
        The same points on the flattened strip.
    partner_ids : (n,) str
        Id of the other family's strip (piece) through each cell.
    over : (n,) bool
        Whether this strip lies over its partner there.

    Returns
    -------
    marks : list of dict
        ``{"with", "cell", "at3d", "at2d", "over"}`` per cell, in order along the strip.
    """
    at3d = np.asarray(at3d, float)
    at2d = np.asarray(at2d, float)
    return [{"with": str(partner_ids[i]), "cell": int(cells[i]), "at3d": at3d[i].tolist(),
             "at2d": at2d[i].tolist(), "over": bool(over[i])} for i in range(len(cells))]


def _improve(colour, chains, closed, sweeps: int = 50):
    """Flip single cells while that removes conflicts (a cell disagreeing with most neighbours)."""
    a, b = [], []
    for cells, cl in zip(chains, closed):
        cells = np.asarray(cells, np.int64)
        a.append(cells[:-1])
        b.append(cells[1:])
        if cl and len(cells) > 1:
            a.append(cells[-1:])
            b.append(cells[:1])
    if not a:
        return colour
    a, b = np.concatenate(a), np.concatenate(b)
    keep = a != b
    a, b = a[keep], b[keep]
    n = len(colour)
    deg = np.bincount(a, minlength=n) + np.bincount(b, minlength=n)
    nb = {}
    for x, y in zip(a.tolist(), b.tolist()):
        nb.setdefault(x, []).append(y)
        nb.setdefault(y, []).append(x)
    for _ in range(sweeps):
        same = colour[a] == colour[b]
        bad = np.bincount(a[same], minlength=n) + np.bincount(b[same], minlength=n)
        flip = 2 * bad > deg
        if not flip.any():
            break
        # Flip an independent set only (no two neighbours at once), so each flip helps.
        order = np.nonzero(flip)[0]
        blocked = np.zeros(n, bool)
        chosen = []
        for c in order:
            if not blocked[c]:
                chosen.append(c)
                blocked[c] = True
                blocked[nb.get(c, [])] = True
        colour[np.asarray(chosen)] ^= True
    return colour
