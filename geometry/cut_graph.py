"""Cut graphs, homology generators and integration of closed 1-forms on the mesh cut open.

The tree-cotree construction (Eppstein; Erickson and Whittlesey's greedy variant gives short loops):
a shortest-path tree ``T`` of the vertices, then a maximum spanning tree ``T*`` of the dual graph on
the edges not in ``T``, weighted by the length of the loop each edge closes. The interior edges in
neither tree are the ``2g`` generators (closed surface); each closes one loop of the homology
basis with ``T``. Cutting along the edges not in ``T*`` opens the surface into a disk; pruning the
dangling branches of ``T`` leaves the cut graph proper (the loops, and on bordered surfaces the
paths joining the boundaries).

Everything here works by levels of rooted trees, so the loops are over tree depth, not over
vertices or faces.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, dijkstra, minimum_spanning_tree

__all__ = ["MeshEdges", "mesh_edges", "tree_levels", "TreeCotree", "tree_cotree",
           "closed_form_basis", "disk_cut", "integrate_on_disk", "cut_jumps"]


@dataclass(frozen=True)
class MeshEdges:
    """Edge structure of a manifold mesh.

    Attributes
    ----------
    E : (e, 2) int
        Undirected edges, ``E[:, 0] < E[:, 1]``.
    FE : (m, 3) int
        Edge of face side ``k -> k+1``.
    S : (m, 3) float
        +1 where that side runs along ``E``'s direction, -1 otherwise.
    EF : (e, 2) int
        The faces on each edge (``EF[e, 1] == -1`` on the boundary).
    boundary : (e,) bool
        Boundary edges.
    """

    E: np.ndarray
    FE: np.ndarray
    S: np.ndarray
    EF: np.ndarray
    boundary: np.ndarray


def mesh_edges(F) -> MeshEdges:
    """Build :class:`MeshEdges` for an edge-manifold mesh."""
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    a = F.reshape(-1)
    b = F[:, [1, 2, 0]].reshape(-1)
    n = int(F.max()) + 1
    key = np.minimum(a, b) * n + np.maximum(a, b)
    # One sort gives the edges, each side's edge and each edge's faces.
    order = np.argsort(key, kind="stable")
    sk = key[order]
    start = np.ones(len(sk), bool)
    start[1:] = sk[1:] != sk[:-1]
    first = np.flatnonzero(start)
    ukey = sk[first]
    E = np.stack([ukey // n, ukey % n], axis=1)
    counts = np.diff(np.append(first, len(sk)))
    FE = np.empty(3 * m, np.int64)
    FE[order] = np.cumsum(start) - 1
    FE = FE.reshape(m, 3)
    S = np.where(F == E[FE, 0], 1.0, -1.0)
    faces = order // 3
    EF = np.full((len(E), 2), -1, dtype=np.int64)
    EF[:, 0] = faces[first]
    two = counts >= 2
    EF[two, 1] = faces[first[two] + 1]
    return MeshEdges(E=E, FE=FE, S=S, EF=EF, boundary=counts == 1)


def tree_levels(parent):
    """Group the nodes of a rooted forest by depth.

    Parameters
    ----------
    parent : (k,) int
        Parent of each node, -1 at roots.

    Returns
    -------
    levels : list of (j,) int
        ``levels[d]`` holds the nodes at depth ``d`` (roots at 0).
    """
    parent = np.asarray(parent, dtype=np.int64)
    depth = _depths(parent)
    order = np.argsort(depth, kind="stable")
    cuts = np.searchsorted(depth[order], np.arange(int(depth.max(initial=0)) + 2))
    return [order[cuts[d]:cuts[d + 1]] for d in range(len(cuts) - 1) if cuts[d + 1] > cuts[d]]


def _depths(parent):
    """Depth of each node of a rooted forest, by pointer doubling (O(log depth) passes)."""
    hops = (parent >= 0).astype(np.int64)
    anc = parent.copy()
    live = np.flatnonzero(anc >= 0)
    while len(live):
        a = anc[live]
        hops[live] += hops[a]
        anc[live] = anc[a]
        live = live[anc[live] >= 0]
    return hops


def _bfs_parents(n, rows, cols, root):
    """Parents of a BFS tree of the undirected graph (rows, cols) on n nodes from ``root``."""
    A = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
    order, pred = breadth_first_order(A, root, directed=False, return_predecessors=True)
    pred = pred.astype(np.int64)
    pred[pred < 0] = -1
    return order, pred


def _edge_ids(E, n, a, b):
    """Row of ``E`` of each vertex pair ``(a, b)`` (any order); ``E`` sorted as from edge_topology."""
    key = np.minimum(a, b) * n + np.maximum(a, b)
    ekey = E[:, 0] * n + E[:, 1]
    return np.searchsorted(ekey, key)


@dataclass(frozen=True)
class TreeCotree:
    """A tree-cotree decomposition.

    Attributes
    ----------
    root : int
        Root vertex of the primal tree.
    vparent : (n,) int
        Parent vertex in the primal tree ``T`` (-1 at the root).
    vparent_edge : (n,) int
        Edge to the parent (-1 at the root).
    in_tree : (e,) bool
        Edges of ``T``.
    in_cotree : (e,) bool
        Edges crossed by the dual tree ``T*``.
    fparent : (m,) int
        Parent face in ``T*`` (-1 at the root face).
    fparent_edge : (m,) int
        Edge shared with the parent face (-1 at the root).
    generators : (k,) int
        Interior edges in neither tree: ``2g`` on a closed surface of genus ``g``.
    """

    root: int
    vparent: np.ndarray
    vparent_edge: np.ndarray
    in_tree: np.ndarray
    in_cotree: np.ndarray
    fparent: np.ndarray
    fparent_edge: np.ndarray
    generators: np.ndarray


def _loops_as_vertices(F, me: MeshEdges, vparent, dist):
    """Re-hang each boundary loop of a shortest-path tree from its one nearest vertex, along the loop.

    The boundary edges' near-zero cost makes a loop act like one vertex only up to ties: on a
    symmetric mesh two vertices of one loop can be reached by interior paths of equal length, and
    the tree path between them then runs through the interior, so the cut graph would cut a piece
    off the disk. Here every loop vertex but the nearest hangs from its neighbour along the loop
    (half the loop each way), so the tree enters each loop once. The nearest vertex's own path to
    the root holds no vertex of its loop (each is farther), so the result is still a tree.

    Returns the new ``vparent (n,)`` and ``dist (n,)`` (the loop's vertices at the entry's distance).
    """
    from .topology import boundary_loops

    vparent, dist = vparent.copy(), dist.copy()
    counts = np.where(me.boundary, 1, 2)
    for loop in boundary_loops(F, edge_topo=(me.E, me.FE, counts)):
        loop = np.asarray(loop, dtype=np.int64)
        if vparent[loop].min() < 0 and (vparent[loop] < 0).sum() == len(loop):
            continue  # a loop unreached from the root (another component)
        L = np.roll(loop, -int(np.argmin(dist[loop])))
        half = len(L) // 2
        vparent[L[1:half + 1]] = L[:half]            # forward from the entry
        vparent[L[half + 1:]] = np.roll(L, -1)[half + 1:]   # backward from the entry
        dist[L[1:]] = dist[L[0]]
    return vparent, dist


def tree_cotree(V, F, me: MeshEdges, root=None) -> TreeCotree:
    """Greedy tree-cotree: shortest-path tree, then the maximum dual spanning tree by loop length.

    On a bordered mesh the boundary edges cost almost nothing in the shortest-path tree (so each
    boundary loop acts like one vertex) and never belong to the dual tree.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    me : MeshEdges
    root : int, optional
        Base vertex (default: the vertex nearest the centroid).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n, m = len(V), len(F)
    E = me.E
    length = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    if root is None:
        from .topology import _used_vertices

        used = _used_vertices(F)
        root = int(used[np.argmin(np.linalg.norm(V[used] - V[used].mean(0), axis=1))])
    w = np.where(me.boundary, 1e-9 * length.mean(), length)
    A = sp.coo_matrix((w, (E[:, 0], E[:, 1])), shape=(n, n)).tocsr()
    dist, pred = dijkstra(A, directed=False, indices=root, return_predecessors=True)
    vparent = pred.astype(np.int64)
    vparent[vparent < 0] = -1
    if me.boundary.any():
        vparent, dist = _loops_as_vertices(F, me, vparent, dist)
    has = vparent >= 0
    vparent_edge = np.full(n, -1, dtype=np.int64)
    vparent_edge[has] = _edge_ids(E, n, np.flatnonzero(has), vparent[has])
    in_tree = np.zeros(len(E), bool)
    in_tree[vparent_edge[has]] = True
    # Dual graph on the interior edges not in T, weighted by the length of the loop they close.
    cand = np.flatnonzero(~in_tree & ~me.boundary)
    loop = dist[E[cand, 0]] + dist[E[cand, 1]] + length[cand]
    f0, f1 = me.EF[cand, 0], me.EF[cand, 1]
    cost = (loop.max(initial=0) + 1.0) - loop  # positive; minimum spanning = maximum loop length
    D = sp.coo_matrix((cost, (f0, f1)), shape=(m, m)).tocsr()
    mst = minimum_spanning_tree(D).tocoo()
    a, b = mst.row.astype(np.int64), mst.col.astype(np.int64)
    # Map the tree's face pairs back to edges.
    ckey = np.minimum(f0, f1) * m + np.maximum(f0, f1)
    order = np.argsort(ckey, kind="stable")
    pos = np.searchsorted(ckey[order], np.minimum(a, b) * m + np.maximum(a, b))
    tedges = cand[order[pos]]
    in_cotree = np.zeros(len(E), bool)
    in_cotree[tedges] = True
    root_face = int(me.EF[vparent_edge[has][0], 0]) if has.any() else 0
    _, fpar = _bfs_parents(m, a, b, root_face)
    fpar_edge = np.full(m, -1, dtype=np.int64)
    child = np.flatnonzero(fpar >= 0)
    # The dual tree edge joining each face to its parent.
    pkey = np.minimum(child, fpar[child]) * m + np.maximum(child, fpar[child])
    fpar_edge[child] = cand[order[np.searchsorted(ckey[order], pkey)]]
    generators = np.flatnonzero(~in_tree & ~in_cotree & ~me.boundary)
    return TreeCotree(root=root, vparent=vparent, vparent_edge=vparent_edge, in_tree=in_tree,
                      in_cotree=in_cotree, fparent=fpar, fparent_edge=fpar_edge, generators=generators)


def closed_form_basis(F, me: MeshEdges, tc: TreeCotree, loops=None):
    """Closed 1-forms spanning the first cohomology: one per generator, one per boundary loop but one.

    Generator form ``k`` is 1 on generator ``k`` and 0 on ``T``, the other generators and the
    boundary; integrated along loop ``j`` (generator ``j`` plus tree paths) it gives
    ``delta_jk``. On a bordered mesh, loop form ``j`` integrates to 1 around boundary loop ``j``
    (in the loop's direction, the surface to its left), to -1 around the last loop and to 0
    around the others. The values on the dual tree's edges follow from closedness face by face,
    leaves first.

    Parameters
    ----------
    F : (m, 3) int
    me : MeshEdges
    tc : TreeCotree
    loops : list of (k,) int, optional
        Boundary loops as from :func:`geometry.topology.boundary_loops`.

    Returns
    -------
    eta : (e, 2g + max(b - 1, 0)) float
    """
    F = np.asarray(F, dtype=np.int64)
    loops = [] if loops is None else list(loops)
    k = len(tc.generators)
    nb = max(len(loops) - 1, 0)
    eta = np.zeros((len(me.E), k + nb))
    eta[tc.generators, np.arange(k)] = 1.0
    if nb:
        n = int(me.E.max()) + 1
        loop_edge = []
        for loop in loops:
            a, b = loop, np.roll(loop, -1)
            ids = _edge_ids(me.E, n, a, b)
            sign = np.where(me.E[ids, 0] == a, 1.0, -1.0)
            free = np.flatnonzero(~tc.in_tree[ids] & ~tc.in_cotree[ids])
            if len(free) == 0:
                raise RuntimeError("a boundary loop lies entirely in the primal tree")
            loop_edge.append((ids[free[0]], sign[free[0]]))
        for j in range(nb):
            e, s = loop_edge[j]
            eta[e, k + j] = s
            e, s = loop_edge[-1]
            eta[e, k + j] = -s
    FE, S = me.FE, me.S
    m = len(F)
    r = np.arange(m)
    side = np.argmax(FE == tc.fparent_edge[:, None], axis=1)  # side of each face on its parent edge
    PE, SPE = FE[r, side], S[r, side]
    E1, S1 = FE[r, (side + 1) % 3], S[r, (side + 1) % 3]
    E2, S2 = FE[r, (side + 2) % 3], S[r, (side + 2) % 3]
    for faces in reversed(tree_levels(tc.fparent)[1:]):
        # closedness of each face fixes its parent edge once its children are done
        eta[PE[faces]] = -SPE[faces, None] * (S1[faces, None] * eta[E1[faces]] + S2[faces, None] * eta[E2[faces]])
    return eta


@dataclass(frozen=True)
class DiskCut:
    """The mesh cut open to a disk.

    Attributes
    ----------
    cut : (e,) bool
        Interior edges of the pruned cut graph (the seams); boundary edges are not marked.
    fparent : (m,) int
        Parent face of a spanning tree of the disk's dual graph (-1 at the root).
    fparent_edge : (m,) int
        The edge shared with the parent.
    generators : (k,) int
        The tree-cotree generator edges (a subset of ``cut``).
    """

    cut: np.ndarray
    fparent: np.ndarray
    fparent_edge: np.ndarray
    generators: np.ndarray


def disk_cut(V, F, me: MeshEdges, tc: TreeCotree | None = None) -> DiskCut:
    """Cut a mesh open to a topological disk along a pruned tree-cotree cut graph.

    The cut graph is every edge not crossed by the dual tree; its dangling branches are pruned,
    keeping the part of ``T`` that joins the endpoints of the non-tree cut edges (generators and,
    on bordered meshes, boundary edges). A disk needs no cut at all.
    """
    F = np.asarray(F, dtype=np.int64)
    n, m = int(F.max()) + 1, len(F)
    if tc is None:
        tc = tree_cotree(V, F, me)
    E = me.E
    nontree = np.flatnonzero(~tc.in_cotree & ~tc.in_tree)  # generators and boundary edges off T
    term = np.bincount(E[nontree].reshape(-1), minlength=n).astype(np.int64)
    # Boundary loops count once each: a loop entirely of tree edges still needs joining.
    if me.boundary.any():
        from .topology import boundary_loops

        counts = np.where(me.boundary, 1, 2)
        for loop in boundary_loops(F, edge_topo=(E, me.FE, counts)):
            term[loop[0]] += 1
    total = term.sum()
    sub = term.copy()
    for verts in reversed(tree_levels(tc.vparent)[1:]):
        np.add.at(sub, tc.vparent[verts], sub[verts])
    keep_tree = np.zeros(len(E), bool)
    has = tc.vparent >= 0
    kv = np.flatnonzero(has & (sub > 0) & (sub < total))
    keep_tree[tc.vparent_edge[kv]] = True
    cut = (~tc.in_cotree & ~tc.in_tree & ~me.boundary) | (keep_tree & ~me.boundary)
    # Spanning tree of the disk: faces joined across interior edges that are not cut.
    joins = np.flatnonzero(~cut & ~me.boundary)
    a, b = me.EF[joins, 0], me.EF[joins, 1]
    _, fpar = _bfs_parents(m, a, b, 0)
    if np.any((fpar < 0) & (np.arange(m) != 0)):
        raise RuntimeError("the cut graph does not leave a connected disk")
    child = np.flatnonzero(fpar >= 0)
    fpar_edge = np.full(m, -1, dtype=np.int64)
    jkey = np.minimum(a, b) * m + np.maximum(a, b)
    order = np.argsort(jkey, kind="stable")
    pkey = np.minimum(child, fpar[child]) * m + np.maximum(child, fpar[child])
    fpar_edge[child] = joins[order[np.searchsorted(jkey[order], pkey)]]
    return DiskCut(cut=cut, fparent=fpar, fparent_edge=fpar_edge, generators=tc.generators)


def integrate_on_disk(F, me: MeshEdges, disk: DiskCut, z):
    """Integrate a closed 1-form over the cut-open disk.

    Parameters
    ----------
    F : (m, 3) int
    me : MeshEdges
    disk : DiskCut
    z : (e,) complex or float
        Edge values of a closed form (integral from ``E[e, 0]`` to ``E[e, 1]``).

    Returns
    -------
    uv : (m, 3) complex
        The integral at each face corner, 0 at corner 0 of the root face.
    """
    F = np.asarray(F, dtype=np.int64)
    z = np.asarray(z).astype(complex)
    m = len(F)
    FE, S = me.FE, me.S
    step = S * z[FE]  # integral along side k -> k+1 of each face
    uv = np.zeros((m, 3), complex)
    root = np.flatnonzero(disk.fparent < 0)[0]
    uv[root] = [0, step[root, 0], step[root, 0] + step[root, 1]]
    par = disk.fparent
    ks = np.argmax(FE == disk.fparent_edge[:, None], axis=1)
    ar = np.arange(m)
    va, vb = F[ar, ks], F[ar, (ks + 1) % 3]
    pp = np.where(par >= 0, par, 0)
    ja = np.argmax(F[pp] == va[:, None], axis=1)
    jb = np.argmax(F[pp] == vb[:, None], axis=1)
    for faces in tree_levels(par)[1:]:
        p, k = par[faces], ks[faces]
        ua = uv[p, ja[faces]]
        ub = uv[p, jb[faces]]
        uv[faces, k] = ua
        uv[faces, (k + 1) % 3] = ub
        uv[faces, (k + 2) % 3] = ub + step[faces, (k + 1) % 3]
    return uv


def cut_jumps(F, me: MeshEdges, uv, edges_):
    """Translation across each given edge: side of ``EF[e, 1]`` minus side of ``EF[e, 0]``.

    Returns
    -------
    jumps : (k,) complex
        Measured at the edge's first vertex; for a closed form it is the same at both ends.
    """
    F = np.asarray(F, dtype=np.int64)
    edges_ = np.asarray(edges_, dtype=np.int64)
    v = me.E[edges_, 0]
    f0, f1 = me.EF[edges_, 0], me.EF[edges_, 1]
    c0 = np.argmax(F[f0] == v[:, None], axis=1)
    c1 = np.argmax(F[f1] == v[:, None], axis=1)
    return uv[f1, c1] - uv[f0, c0]
