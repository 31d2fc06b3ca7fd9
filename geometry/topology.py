"""Combinatorial topology of triangle meshes: edges, boundary loops, components, Euler
characteristic and genus, orientation, and the checks a mesh must pass before conformal maps.

All functions take ``F : (m, 3) int`` (and ``V : (n, 3) float`` where geometry matters) and are
vectorised with numpy/scipy; only boundary-loop walking loops in Python, over boundary vertices.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components as _cc

from .errors import InputError
from .laplacian import cross as _cross

__all__ = [
    "edges", "edge_topology", "boundary_loops", "loop_length", "connected_components", "mesh_topology",
    "check_mesh", "prepare_mesh", "orient_faces", "keep_largest_component", "remove_unreferenced",
]


def _unique(key, return_inverse=False, return_counts=False):
    """``np.unique`` for 1-D integer keys by one argsort (numpy's hash-based unique is several
    times slower on the half-edge keys of large meshes)."""
    key = np.asarray(key)
    order = np.argsort(key, kind="stable")
    sk = key[order]
    start = np.ones(len(sk), bool)
    start[1:] = sk[1:] != sk[:-1]
    uniq = sk[start]
    out = [uniq]
    if return_inverse:
        inv = np.empty(len(key), np.int64)
        inv[order] = np.cumsum(start) - 1
        out.append(inv)
    if return_counts:
        out.append(np.diff(np.append(np.flatnonzero(start), len(sk))))
    return out[0] if len(out) == 1 else tuple(out)


def _used_vertices(F):
    """Sorted vertex indices that some face uses."""
    F = np.asarray(F, dtype=np.int64)
    n = int(F.max()) + 1 if F.size else 0
    mark = np.zeros(n, bool)
    mark[F.reshape(-1)] = True
    return np.flatnonzero(mark)


def _halfedges(F):
    """Directed half-edges ``(m*3, 2)``: corner k of face f gives ``F[f, k] -> F[f, (k+1) % 3]``."""
    F = np.asarray(F, dtype=np.int64)
    return np.stack([F.reshape(-1), F[:, [1, 2, 0]].reshape(-1)], axis=1)


def edge_topology(F):
    """Undirected edges of a mesh and how faces use them.

    Parameters
    ----------
    F : (m, 3) int
        Triangles.

    Returns
    -------
    E : (e, 2) int64
        Unique undirected edges, each with ``E[:, 0] < E[:, 1]``, sorted.
    FE : (m, 3) int64
        ``FE[f, k]`` is the row of ``E`` of the edge from corner ``k`` to corner ``k+1`` of
        face ``f``, i.e. of ``(F[f, k], F[f, (k+1) % 3])``.
    counts : (e,) int64
        How many faces use each edge (1 on the boundary, 2 inside, more if non-manifold).
    """
    H = _halfedges(F)
    n = int(H.max()) + 1 if len(H) else 0
    # Integer keys make the unique ~10x faster than np.unique(axis=0).
    key = np.minimum(H[:, 0], H[:, 1]) * n + np.maximum(H[:, 0], H[:, 1])
    ukey, inverse, counts = _unique(key, return_inverse=True, return_counts=True)
    E = np.stack([ukey // n, ukey % n], axis=1) if n else np.zeros((0, 2), np.int64)
    return E, inverse.reshape(-1, 3), counts


def edges(F):
    """Unique undirected edges ``(e, 2) int64`` with ``E[:, 0] < E[:, 1]``."""
    return edge_topology(F)[0]


def boundary_loops(F, *, edge_topo=None):
    """Boundary loops of a manifold mesh, each an ordered vertex array.

    A loop follows the boundary half-edges in the direction of the faces' orientation, so with
    counter-clockwise faces the surface lies to the left of it. Loops are returned longest first.

    Parameters
    ----------
    F : (m, 3) int
        Triangles of an edge-manifold, consistently oriented mesh.

    Returns
    -------
    loops : list of (k,) int64

    ``edge_topo`` optionally passes :func:`edge_topology`'s result for ``F`` (saves its work).
    """
    H = _halfedges(F)
    n = int(H.max()) + 1 if len(H) else 0
    # A half-edge is on the boundary when its edge has one face only.
    _, FE, counts = edge_topology(F) if edge_topo is None else edge_topo
    bnd = H[counts[FE.reshape(-1)] == 1]
    if len(bnd) == 0:
        return []
    nxt = np.full(n, -1, dtype=np.int64)
    nxt[bnd[:, 0]] = bnd[:, 1]
    seen = np.zeros(n, dtype=bool)
    loops = []
    for start in bnd[:, 0]:
        if seen[start]:
            continue
        loop = [start]
        seen[start] = True
        v = nxt[start]
        while v != start and v >= 0 and not seen[v]:
            loop.append(v)
            seen[v] = True
            v = nxt[v]
        loops.append(np.asarray(loop, dtype=np.int64))
    loops.sort(key=len, reverse=True)
    return loops


def loop_length(V, loop) -> float:
    """Length of a closed vertex loop (a boundary loop of :func:`boundary_loops`)."""
    V = np.asarray(V, float)
    loop = np.asarray(loop, np.int64)
    return float(np.linalg.norm(V[np.roll(loop, -1)] - V[loop], axis=1).sum())


def connected_components(F):
    """Connected components of a mesh (faces sharing a vertex are connected).

    Parameters
    ----------
    F : (m, 3) int
        Triangles.

    Returns
    -------
    count : int
        Number of components.
    face_labels : (m,) int64
        Component of each face, ``0 .. count-1``, numbered by decreasing face count.
    """
    F = np.asarray(F, dtype=np.int64)
    n = int(F.max()) + 1
    m = len(F)
    # Bipartite face-vertex graph: faces are nodes 0..m-1, vertices m..m+n-1.
    rows = np.repeat(np.arange(m), 3)
    A = sp.coo_matrix((np.ones(3 * m), (rows, F.reshape(-1) + m)), shape=(m + n, m + n))
    count, labels = _cc(A, directed=False)
    face_labels = labels[:m]
    uniq, inv, sizes = _unique(face_labels, return_inverse=True, return_counts=True)
    order = np.argsort(-sizes, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return len(uniq), rank[inv].astype(np.int64)


def mesh_topology(V, F, *, edge_topo=None, components=None):
    """Topology of a mesh: counts, components, boundary loops, Euler characteristic and genus.

    Vertices that no face uses are not counted (they are not part of the surface).

    Parameters
    ----------
    V : (n, 3) float
        Vertices.
    F : (m, 3) int
        Triangles of an edge-manifold mesh.

    Returns
    -------
    topology : dict
        ``vertices, faces, edges, components, boundaries, euler, genus`` (ints). ``genus`` is the
        sum over components of ``(2 - b_i - chi_i) / 2``.

    ``edge_topo`` and ``components`` optionally pass :func:`edge_topology` and
    :func:`connected_components` results for ``F``.
    """
    F = np.asarray(F, dtype=np.int64)
    et = edge_topology(F) if edge_topo is None else edge_topo
    E = et[0]
    used = _used_vertices(F)
    nv, ne, nf = len(used), len(E), len(F)
    euler = nv - ne + nf
    count, labels = connected_components(F) if components is None else components
    loops = boundary_loops(F, edge_topo=et)
    # Per-component Euler characteristic and boundary count give each component's genus.
    vlab = np.full(int(F.max()) + 1, -1, dtype=np.int64)
    vlab[F.reshape(-1)] = np.repeat(labels, 3)
    chi = (np.bincount(vlab[used], minlength=count)
           - np.bincount(vlab[E[:, 0]], minlength=count)
           + np.bincount(labels, minlength=count))
    b = np.bincount([vlab[loop[0]] for loop in loops], minlength=count) if loops else np.zeros(count, int)
    genus = int(np.sum((2 - b - chi) // 2))
    return {"vertices": int(nv), "faces": int(nf), "edges": int(ne), "components": int(count),
            "boundaries": len(loops), "euler": int(euler), "genus": genus}


def orient_faces(F, V=None, *, edge_topo=None, components=None):
    """Orient the faces of each component consistently (outward for closed components if ``V``).

    Parameters
    ----------
    F : (m, 3) int
        Triangles of an edge-manifold mesh.
    V : (n, 3) float, optional
        Vertices; when given, each closed component is turned so its signed volume is positive
        (normals point outward).

    Returns
    -------
    F : (m, 3) int64
        A new array, faces flipped where needed.
    orientable : bool
        False if some component is not orientable (then ``F`` is returned unchanged).

    ``edge_topo`` and ``components`` optionally pass :func:`edge_topology` and
    :func:`connected_components` results for ``F``.
    """
    out, ok, _ = _orient(F, V, edge_topo, components)
    return out, ok


def _interior_pairs(FE, counts):
    """The two half-edges (``3 f + k``) of each interior edge."""
    hid = np.flatnonzero(counts[FE.reshape(-1)] == 2)
    order = hid[np.argsort(FE.reshape(-1)[hid], kind="stable")]
    return order[0::2], order[1::2]


def _orient(F, V, edge_topo, components, pairs=None):
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    E, FE, counts = edge_topology(F) if edge_topo is None else edge_topo
    H = _halfedges(F)
    a, b = _interior_pairs(FE, counts) if pairs is None else pairs
    fa, fb = a // 3, b // 3
    same = H[a, 0] == H[b, 0]  # same direction: the two faces disagree
    # Double cover of the dual graph: node f (kept) and f + m (flipped).
    r = np.concatenate([fa, fa + m])
    c = np.concatenate([np.where(same, fb + m, fb), np.where(same, fb, fb + m)])
    A = sp.coo_matrix((np.ones(len(r)), (r, c)), shape=(2 * m, 2 * m))
    _, lab = _cc(A, directed=False)
    if np.any(lab[:m] == lab[m:]):
        return F.copy(), False, np.zeros(m, bool)
    flip = lab[:m] > lab[m:]
    out = F.copy()
    out[flip] = out[flip][:, ::-1]
    if V is not None:
        out, flip = _outward(out, V, (E, FE, counts), flip, components)
    return out, True, flip


def _outward(out, V, edge_topo, flip, components):
    """Turn closed components of consistently oriented faces so their volume is positive."""
    E, FE, counts = edge_topo
    V = np.asarray(V, dtype=np.float64)
    count, labels = connected_components(out) if components is None else components
    # Reversing a face (a, b, c) -> (c, b, a) permutes its sides: 0 <- 1, 1 <- 0, 2 <- 2.
    FE2 = FE.copy()
    FE2[flip] = FE[flip][:, [1, 0, 2]]
    loops = boundary_loops(out, edge_topo=(E, FE2, counts))
    vlab = np.full(int(out.max()) + 1, -1, dtype=np.int64)
    vlab[out.reshape(-1)] = np.repeat(labels, 3)
    open_comp = {int(vlab[loop[0]]) for loop in loops}
    P = V[out]
    vol = np.einsum("ij,ij->i", P[:, 0], _cross(P[:, 1], P[:, 2]))
    cvol = np.bincount(labels, weights=vol, minlength=count)
    turn = np.array([(c not in open_comp) and cvol[c] < 0 for c in range(count)])
    tf = turn[labels]
    out[tf] = out[tf][:, ::-1]
    flip = flip ^ tf
    return out, flip


def remove_unreferenced(V, F):
    """Drop vertices that no face uses.

    Returns
    -------
    V : (k, 3) float64
    F : (m, 3) int64
    old_index : (k,) int64
        Index in the input of each kept vertex.
    """
    F = np.asarray(F, dtype=np.int64)
    used = _used_vertices(F)
    new = np.full(len(V), -1, dtype=np.int64)
    new[used] = np.arange(len(used))
    return np.asarray(V, dtype=np.float64)[used], new[F], used


def keep_largest_component(V, F):
    """Keep the component with the most faces.

    Returns
    -------
    V : (k, 3) float64
    F : (m', 3) int64
    old_index : (k,) int64
        Index in the input of each kept vertex.
    """
    _, labels = connected_components(F)
    return remove_unreferenced(V, np.asarray(F, dtype=np.int64)[labels == 0])


def _few(idx, k=5):
    idx = np.asarray(idx).reshape(-1)
    text = ", ".join(str(int(i)) for i in idx[:k])
    return text + (", ..." if len(idx) > k else "")


def check_mesh(V, F, *, path=None, allow_components=False):
    """Check that a mesh is a surface the conformal core can map; raise :class:`InputError` if not.

    Checks, in order: shapes and indices, degenerate triangles (repeated corners or zero area),
    non-manifold edges (used by more than two faces), non-manifold vertices (several fans of faces
    meeting at one vertex), orientability, and (unless ``allow_components``) a single component.
    An orientable mesh whose faces are inconsistently oriented passes: use :func:`orient_faces`.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    path : str or os.PathLike, optional
        The file the mesh came from, for the message.
    allow_components : bool
        Accept several components.
    """
    _check(V, F, path, allow_components)


def prepare_mesh(V, F, *, path=None):
    """:func:`check_mesh`, orient the faces (outward where closed) and compute the topology,
    sharing one edge analysis.

    Returns
    -------
    F : (m, 3) int64
        Consistently oriented faces.
    topology : dict
        As :func:`mesh_topology`.
    """
    V = np.asarray(V, dtype=np.float64)
    (E, FE, counts), comps, (F1, flip) = _check(V, F, path, False)
    F2, flip = _outward(F1, V, (E, FE, counts), flip, comps)
    FE2 = FE.copy()
    FE2[flip] = FE[flip][:, [1, 0, 2]]
    return F2, mesh_topology(V, F2, edge_topo=(E, FE2, counts), components=comps)


def _check(V, F, path, allow_components):
    """:func:`check_mesh`, returning the edge topology and components it computed."""
    V = np.asarray(V)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise InputError(f"mesh arrays have the wrong shapes: V {V.shape}, F {F.shape}", path=path)
    if len(F) == 0:
        raise InputError("the mesh has no faces", path=path)
    if F.min() < 0 or F.max() >= len(V):
        raise InputError("faces refer to vertices that do not exist", path=path)
    if not np.isfinite(V).all():
        raise InputError("some vertices have non-finite coordinates", path=path)
    F = F.astype(np.int64)
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    P = V[F].astype(np.float64)
    area2 = np.linalg.norm(_cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    l2 = np.concatenate([np.sum((P[:, 1] - P[:, 0]) ** 2, 1), np.sum((P[:, 2] - P[:, 1]) ** 2, 1),
                         np.sum((P[:, 0] - P[:, 2]) ** 2, 1)])
    scale = np.median(l2) if len(l2) else 1.0
    degenerate = repeated | (area2 <= 1e-12 * max(scale, np.finfo(float).tiny))
    if degenerate.any():
        bad = np.flatnonzero(degenerate)
        raise InputError(f"{len(bad)} degenerate triangles (repeated corners or zero area), "
                         f"faces {_few(bad)}", path=path,
                         hint="remesh the surface (rig mesh) or remove the slivers in a mesh editor")
    E, FE, counts = edge_topology(F)
    if counts.max() > 2:
        bad = E[counts > 2]
        raise InputError(f"{len(bad)} non-manifold edges (shared by more than two faces), "
                         f"e.g. between vertices {bad[0, 0]} and {bad[0, 1]} at "
                         f"{np.round(np.asarray(V[bad[0, 0]], float), 3).tolist()}", path=path,
                         hint="repair non-manifold edges (pymeshlab meshing_repair_non_manifold_edges)")
    # Fans around each vertex: corners (f, v) and (g, v) are linked when faces f and g share an
    # edge containing v. A manifold vertex has exactly one fan.
    m = len(F)
    corner = np.arange(3 * m).reshape(m, 3)
    ha, hb = _interior_pairs(FE, counts)
    fa, ka = ha // 3, ha % 3
    fb, kb = hb // 3, hb % 3
    # Half-edge (f, k) runs from corner k to corner k+1; match the corners by vertex.
    a0, a1 = corner[fa, ka], corner[fa, (ka + 1) % 3]
    b0, b1 = corner[fb, kb], corner[fb, (kb + 1) % 3]
    Fl = F.reshape(-1)
    b_for_a0 = np.where(Fl[b0] == Fl[a0], b0, b1)
    b_for_a1 = np.where(Fl[b0] == Fl[a1], b0, b1)
    r = np.concatenate([a0, a1])
    c = np.concatenate([b_for_a0, b_for_a1])
    A = sp.coo_matrix((np.ones(len(r)), (r, c)), shape=(3 * m, 3 * m))
    _, fan = _cc(A, directed=False)
    pairs = _unique(Fl * (3 * m) + fan)
    fans_per_vertex = np.bincount(pairs // (3 * m), minlength=len(V))
    if fans_per_vertex.max() > 1:
        bad = np.flatnonzero(fans_per_vertex > 1)
        raise InputError(f"{len(bad)} non-manifold vertices (several sheets of faces meet at one "
                         f"point), vertices {_few(bad)}, the first at "
                         f"{np.round(np.asarray(V[bad[0]], float), 3).tolist()}", path=path,
                         hint="split or remove them (pymeshlab meshing_repair_non_manifold_vertices)")
    F1, orientable, flip = _orient(F, None, (E, FE, counts), None, pairs=(ha, hb))
    if not orientable:
        raise InputError("the surface is not orientable (like a Moebius strip): it has no "
                         "consistent outside", path=path,
                         hint="a woven surface needs two sides; check the mesh for a twisted band")
    comps = connected_components(F)
    if not allow_components:
        count, labels = comps
        if count > 1:
            sizes = np.bincount(labels)
            raise InputError(f"the mesh has {count} separate components (the largest has "
                             f"{sizes[0]} faces, the others {int(sizes[1:].sum())})", path=path,
                             hint="use --keep-largest to keep only the largest component")
    return (E, FE, counts), comps, (F1, flip)
