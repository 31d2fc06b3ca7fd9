"""Crossing marks that meet: both partners' marks of a crossing over one point of the surface.

A crossing's two strips are two different folded papers over the surface, a sag apart. Marking on
each the point nearest the surface point of the crossing (the closest point of each quad) puts the
two marks on two different normals of the surface: carried back to the mesh they land up to the
quads' sag apart along it (1.84 mm on the Kitten at 200 mm), and the woven strips, aligned mark on
mark, are pulled sideways by as much.

Here the mark of a crossing is where the surface's normal line through the crossing's surface point
``X`` pierces each strip: the h strip's mark and the v strip's mark then lie on one line through
``X`` along the normal, one above the other as the woven papers lie, and both carried back to the
mesh (closest points) come to ``X``. Where the line misses a strip's quads (a strip's tip folded
away from the normal) the quad's closest point to ``X`` is taken, as before.
"""
from __future__ import annotations

import numpy as np

from ..mesh_distance import closest_point_triangle
from ..raycast import RayScene
from .quads import quad_triangles

__all__ = ["surface_points", "candidate_quads", "pierce_marks", "meeting_marks", "marks_apart"]


def surface_points(scene: RayScene, points):
    """Closest points of the mesh and the normals of their faces.

    Parameters
    ----------
    scene : RayScene
    points : (p, 3) float

    Returns
    -------
    X : (p, 3) float
        The closest point of the mesh to each point (exact in float64 on the face Open3D finds).
    N : (p, 3) float
        The unit normal of that face.
    """
    P = np.asarray(points, float).reshape(-1, 3)
    f = scene.nearest_faces(P)
    T = scene.V[scene.F[f]]
    X, _ = closest_point_triangle(P, T[:, 0], T[:, 1], T[:, 2])
    return X, scene.face_normals[f]


def candidate_quads(points, mark_key, quad_key, T3, k: int = 5):
    """For each mark, the ``k`` quads of its group nearest its point (exact point-triangle distance).

    Parameters
    ----------
    points : (p, 3) float
        The marks' points.
    mark_key : (p,) int
        Each mark's group (its strip piece and crossing cell, as one integer).
    quad_key : (n,) int
        Each quad's group.
    T3 : (n, 2, 3, 3) float
        The quads' fold triangles.
    k : int

    Returns
    -------
    quads : (p, k) int
        Indices into the quads, nearest first; a group of fewer than ``k`` repeats its nearest.
    """
    points = np.asarray(points, float)
    mark_key = np.asarray(mark_key, np.int64)
    quad_key = np.asarray(quad_key, np.int64)
    order = np.argsort(quad_key, kind="stable")
    sk = quad_key[order]
    lo = np.searchsorted(sk, mark_key, side="left")
    hi = np.searchsorted(sk, mark_key, side="right")
    count = hi - lo
    if np.any(count == 0):
        raise ValueError("a mark's crossing cell has no quad on its strip")
    # Every (mark, quad of its group) pair at once.
    mark = np.repeat(np.arange(len(points)), count)
    start = np.repeat(lo - np.concatenate([[0], np.cumsum(count)[:-1]]), count)
    quad = order[start + np.arange(len(mark))]
    t = T3[quad].reshape(-1, 3, 3)
    x = np.repeat(points[mark], 2, axis=0)
    d = np.linalg.norm(closest_point_triangle(x, t[:, 0], t[:, 1], t[:, 2])[0] - x, axis=1).reshape(-1, 2).min(axis=1)
    by = np.lexsort((d, mark))  # per mark, nearest first
    mark, quad = mark[by], quad[by]
    rank = np.arange(len(mark)) - np.repeat(np.concatenate([[0], np.cumsum(count)[:-1]]), count)
    out = np.repeat(quad[np.concatenate([[0], np.cumsum(count)[:-1]])][:, None], k, axis=1)
    keep = rank < k
    out[mark[keep], rank[keep]] = quad[keep]
    return out


def _line_triangle(X, N, A, B, C):
    """Where the lines ``X + lam N`` meet the planes of triangles ``ABC`` (row by row).

    Returns ``lam (k,)`` and barycentrics ``(k, 3)``; lines parallel to their plane get
    ``lam = inf``.
    """
    e1, e2 = B - A, C - A
    p = np.cross(N, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12 * np.maximum(np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1), 1e-300)
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = X - A
    b1 = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    b2 = np.einsum("ij,ij->i", N, q) * inv
    lam = np.where(ok, np.einsum("ij,ij->i", e2, q) * inv, np.inf)
    return lam, np.stack([1 - b1 - b2, b1, b2], axis=1)


def _on_paper(P, T3):
    """Closest point of the triangles ``T3 (p, j, 3, 3)`` to each point ``P (p, 3)``: the index of
    the triangle and the barycentrics there."""
    p, j = T3.shape[:2]
    rows = np.repeat(np.arange(p), j)
    Tf = T3.reshape(-1, 3, 3)
    Xc, lam = closest_point_triangle(P[rows], Tf[:, 0], Tf[:, 1], Tf[:, 2])
    d = np.linalg.norm(Xc - P[rows], axis=1).reshape(p, j)
    best = np.argmin(d, axis=1)
    return best, lam.reshape(p, j, 3)[np.arange(p), best]


def _paper_triangles(Q3, Q2, diag02):
    """Each mark's quads ``(p, k, 4, 3)`` and flattened ``(p, k, 4, 2)`` as their folded triangles:
    ``(p, 2 k, 3, 3)`` and ``(p, 2 k, 3, 2)``."""
    p, k = Q3.shape[:2]
    return (quad_triangles(Q3.reshape(p * k, 4, 3), diag02.reshape(-1)).reshape(p, 2 * k, 3, 3),
            quad_triangles(Q2.reshape(p * k, 4, 2), diag02.reshape(-1)).reshape(p, 2 * k, 3, 2))


def pierce_marks(X, N, Q3, Q2, diag02, scene: RayScene | None = None, steps: int = 4):
    """The marks of crossings on their strips: where the normal line at each crossing meets the strip.

    Parameters
    ----------
    X : (p, 3) float
        The surface point of each crossing (on the mesh).
    N : (p, 3) float
        The surface's unit normal there.
    Q3 : (p, k, 4, 3) float
        The ``k`` quads of the mark's strip around the crossing (e.g. the cell's middle quad and its
        two neighbours along the strip; repeat a quad to fill).
    Q2 : (p, k, 4, 2) float
        The same quads flattened.
    diag02 : (p, k) bool
        Their fold diagonals.
    scene : RayScene, optional
        The mesh. With it, each mark is then slid over its paper until its closest point of the
        mesh is ``X`` (``steps`` fixed-point steps): where the paper stands off the surface by more
        than the surface's radius of curvature (a thin ear or tail), the normal line's point is no
        longer the paper's point nearest ``X``, and the closest point of the mesh is how a mark is
        carried back to the surface.
    steps : int
        Where the paper stands far off a tightly curved surface, the carried point follows the
        mark much less than one for one and each step closes only part of the miss: on the Bimba's
        ear the worst crossing's marks landed 2.1 mm apart after 2 steps, 1.1 after 3, 0.9 after 4
        (and no nearer after 8).

    Returns
    -------
    at3 : (p, 3) float
        The marks on the folded strip in 3D.
    at2 : (p, 2) float
        The same points on the flattened strip.
    pierced : (p,) bool
        False where the normal line missed the quads and the closest point was taken instead.
    """
    X = np.asarray(X, float)
    N = np.asarray(N, float)
    p, k = Q3.shape[:2]
    T3, T2 = _paper_triangles(Q3, Q2, diag02)
    rows = np.repeat(np.arange(p), 2 * k)
    A, B, C = (T3[:, :, i].reshape(-1, 3) for i in range(3))
    lam, bary = _line_triangle(X[rows], N[rows], A, B, C)
    # Inside the triangle (a hair of slack, so a line through a shared edge is not lost between
    # the two triangles); the nearest such plane along the line is the strip's paper there.
    inside = np.all(bary >= -1e-9, axis=1) & np.isfinite(lam)
    cost = np.where(inside, np.abs(lam), np.inf).reshape(p, 2 * k)
    best = np.argmin(cost, axis=1)
    pierced = np.isfinite(cost[np.arange(p), best])
    bary = bary.reshape(p, 2 * k, 3)[np.arange(p), best]
    # Missed: the closest point of the quads, as the marks were placed before.
    if not pierced.all():
        miss = np.flatnonzero(~pierced)
        best[miss], bary[miss] = _on_paper(X[miss], T3[miss])
    at3 = np.einsum("pc,pcd->pd", bary, T3[np.arange(p), best])
    if scene is not None:
        keep = at3.copy()
        err_keep = np.full(p, np.inf)
        for step in range(steps + 1):
            Y, _ = surface_points(scene, at3)
            err = np.linalg.norm(Y - X, axis=1)
            better = err < err_keep
            keep[better], err_keep[better] = at3[better], err[better]
            if step == steps:
                break
            # The carried point moves with the mark about one for one along the surface: move the
            # mark back by the carried point's miss, then back onto its paper.
            best, bary = _on_paper(at3 - (Y - X), T3)
            at3 = np.einsum("pc,pcd->pd", bary, T3[np.arange(p), best])
        # Only steps that brought the carried mark nearer are kept (a fixed point near a fold may
        # oscillate); the barycentrics are those of the kept points.
        best, bary = _on_paper(keep, T3)
        at3 = np.einsum("pc,pcd->pd", bary, T3[np.arange(p), best])
    at2 = np.einsum("pc,pcd->pd", bary, T2[np.arange(p), best])
    return at3, at2, pierced


def meeting_marks(scene: RayScene, cell, centres, Q3, Q2, diag02, rounds: int = 2):
    """Both marks of every crossing, placed so that carried to the mesh they land together.

    Each crossing starts from the surface point of its cell's conformal centre (both marks pierce
    the normal line there, :func:`pierce_marks`). Where the two marks, carried back to the mesh by
    closest points, still land apart (a paper further off the surface than the surface's radius of
    curvature: no point of that paper comes back to the centre), the crossing's point moves to
    where the mark of the paper farther off the surface landed, and both marks are placed again;
    per crossing the round whose marks land nearest each other is kept. Crossings still apart try
    more landings: points between the two, and each mark kept with the other slid onto its landing.

    Parameters
    ----------
    scene : RayScene
    cell : (p,) int
        The crossing of each mark; every crossing has two marks (its h and its v strip).
    centres : (c, 3) float
        A surface point per crossing (indexed by ``cell``).
    Q3, Q2, diag02
        As for :func:`pierce_marks`, per mark.
    rounds : int

    Returns
    -------
    at3 : (p, 3) float
    at2 : (p, 2) float
    apart : (c,) float
        How far apart each crossing's two marks land on the mesh (NaN for crossings without marks).
    """
    cell = np.asarray(cell, np.int64)
    nc = len(centres)
    X, N = surface_points(scene, np.asarray(centres, float))
    best3, best2 = None, None
    best_apart = np.full(nc, np.inf)
    count = np.bincount(cell, minlength=nc)
    for _ in range(rounds):
        at3, at2, _ = pierce_marks(X[cell], N[cell], Q3, Q2, diag02, scene)
        C, _ = surface_points(scene, at3)
        # The two landing points of each crossing: their mean, and how far apart they are.
        mean = np.stack([np.bincount(cell, C[:, d], nc) for d in range(3)], axis=1) / np.maximum(count, 1)[:, None]
        apart = 2.0 * np.linalg.norm(C - mean[cell], axis=1)
        apart = np.bincount(cell, apart, nc) / np.maximum(count, 1)
        if best3 is None:
            best3, best2 = at3.copy(), at2.copy()
        better = apart < best_apart
        take = better[cell]
        best3[take], best2[take] = at3[take], at2[take]
        best_apart = np.where(better, apart, best_apart)
        # The next round aims both marks at where the mark of the paper farther off the surface
        # landed: that paper reaches only part of the mesh by closest points, the nearer one
        # reaches about any point under it.
        off = np.linalg.norm(at3 - C, axis=1)
        far = np.full(nc, -1)
        order = np.argsort(off)  # the last write per cell is its farthest mark
        far[cell[order]] = order
        target = np.where((far >= 0)[:, None], C[np.maximum(far, 0)], mean)
        X, N = surface_points(scene, target)
    # Where the marks still land apart (a fold over a tight bend, where aiming at the far paper's
    # landing overshoots), try the other landings as well, on those crossings alone: the nearer
    # paper's, and each point a quarter of the way between the two (over 0.1% of the diagonal apart).
    diag = float(np.linalg.norm(np.ptp(scene.V, axis=0)))
    bad = np.flatnonzero((count == 2) & (best_apart > 1e-3 * diag))
    if len(bad):
        sel = np.flatnonzero(np.isin(cell, bad))
        pair = sel[np.argsort(cell[sel], kind="stable")].reshape(-1, 2)  # the two marks of each bad crossing
        C, _ = surface_points(scene, best3[pair.ravel()])
        Ca, Cb = C[0::2], C[1::2]
        for f in (0.0, 0.25, 0.5, 0.75, 1.0):
            X, N = surface_points(scene, (1 - f) * Ca + f * Cb)
            at3, at2, _ = pierce_marks(np.repeat(X, 2, axis=0), np.repeat(N, 2, axis=0), Q3[pair.ravel()],
                                       Q2[pair.ravel()], diag02[pair.ravel()], scene)
            L, _ = surface_points(scene, at3)
            apart = np.linalg.norm(L[0::2] - L[1::2], axis=1)
            better = apart < best_apart[cell[pair[:, 0]]]
            take = pair[better].ravel()
            best3[take], best2[take] = at3[np.repeat(better, 2)], at2[np.repeat(better, 2)]
            best_apart[cell[pair[better, 0]]] = apart[better]
        # And one mark kept, the other slid to where the kept one lands (on the real plaque at 24
        # strips the worst crossing's marks landed 1.00 mm apart after the tries above, the mark
        # of the paper 1.5 mm off the cast 1.47 mm from its landing; the other paper's mark, moved
        # 0.9 mm, lands within 0.06 mm of it).
        for keep, move in ((0, 1), (1, 0)):
            mv = pair[:, move]
            target, _ = surface_points(scene, best3[pair[:, keep]])
            X, N = surface_points(scene, target)
            at3, at2, _ = pierce_marks(X, N, Q3[mv], Q2[mv], diag02[mv], scene)
            L, _ = surface_points(scene, at3)
            apart = np.linalg.norm(L - target, axis=1)
            better = apart < best_apart[cell[pair[:, 0]]]
            best3[mv[better]], best2[mv[better]] = at3[better], at2[better]
            best_apart[cell[pair[better, 0]]] = apart[better]
        # Last, where a paper cuts a sharp edge's corner, closest points carry a whole wedge of it
        # onto the edge and no step of a fixed point gets across: search the mark's own quads
        # for the point that lands nearest the other mark's landing (on a plate with a square
        # hole, 24 + 24 at 200 mm, the worst crossing's marks 1.08 -> 0.92 mm apart).
        for keep, move in ((0, 1), (1, 0)):
            sel = np.flatnonzero(best_apart[cell[pair[:, 0]]] > 1e-3 * diag)
            if not len(sel):
                break
            mv, kp = pair[sel, move], pair[sel, keep]
            target, _ = surface_points(scene, best3[kp])
            at3, at2, apart = _nearest_landing(scene, target, Q3[mv], Q2[mv], diag02[mv])
            better = apart < best_apart[cell[kp]]
            best3[mv[better]], best2[mv[better]] = at3[better], at2[better]
            best_apart[cell[kp[better]]] = apart[better]
    return best3, best2, np.where(count > 0, best_apart, np.nan)


def _nearest_landing(scene, target, Q3, Q2, diag02, k: int = 12):
    """The point of each mark's quads (``Q3 (p, q, 4, 3)``, on a barycentric grid of ``k`` steps
    per triangle) whose closest point of the mesh lies nearest ``target (p, 3)``: the point in 3D,
    flattened, and how far its landing is from the target."""
    p = len(Q3)
    T3, T2 = _paper_triangles(Q3, Q2, diag02)
    i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    inside = i + j <= k
    b = np.stack([k - i[inside] - j[inside], i[inside], j[inside]], axis=1) / k  # (g, 3)
    P3 = np.einsum("gc,ptcd->ptgd", b, T3).reshape(p, -1, 3)
    P2 = np.einsum("gc,ptcd->ptgd", b, T2).reshape(p, -1, 2)
    L, _ = surface_points(scene, P3.reshape(-1, 3))
    d = np.linalg.norm(L.reshape(p, -1, 3) - target[:, None], axis=2)
    best = np.argmin(d, axis=1)
    r = np.arange(p)
    return P3[r, best], P2[r, best], d[r, best]


def marks_apart(scene: RayScene, strips):
    """How far apart the two marks of each crossing land, carried to the mesh by closest points.

    Parameters
    ----------
    scene : RayScene
        The mesh.
    strips : list of Strip
        With their ``crossings`` (``"with"``, ``"cell"``, ``"at3d"``).

    Returns
    -------
    apart : (c,) float
        Per crossing (once, from its h strip), the distance between its two marks' closest mesh points.
    """
    by_id = {s.id: s for s in strips}
    a, b = [], []
    for s in strips:
        if s.family != "h":
            continue
        for c in s.crossings:
            other = next((d for d in by_id[c["with"]].crossings if d["cell"] == c["cell"]), None)
            if other is not None:
                a.append(c["at3d"])
                b.append(other["at3d"])
    if not a:
        return np.zeros(0)
    Xa, _ = surface_points(scene, np.asarray(a, float))
    Xb, _ = surface_points(scene, np.asarray(b, float))
    return np.linalg.norm(Xa - Xb, axis=1)
