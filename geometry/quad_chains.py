"""Quads at the crossings of the two families' cut lines, shared by both families.

The corners of every quad are the points of the surface where an h cut line (a level of ``t``)
crosses a v cut line (a level of ``s``). Each crossing is located once, by its label ``(j, k)`` (the
indices of its two levels, reduced modulo the periods), so the h strip and the v strip through a
crossing cell use the very same four 3D points. A quad is folded along its shorter diagonal into two
triangles; those triangles are the paper surface (and what :mod:`geometry.flatten` unfolds), so
nonplanarity, area and distance to the mesh are all measured on them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .errors import InputError
from .raycast import RayScene
from .strips import StripFrame

__all__ = ["Crossings", "locate_crossings", "cell_corners", "nonplanarity", "fold_diagonal",
           "quad_triangles", "quad_areas", "distance_to_mesh", "point_triangle_distance",
           "closest_point_triangle", "MeshDistance"]


@dataclass(frozen=True)
class Crossings:
    """The crossing points of the two families' cut lines on the surface.

    Attributes
    ----------
    points : (P, 3) float
        Positions on the mesh.
    pid : (Js, Kt) int
        ``pid[j, k]``: the point where s-level ``j`` (a v cut line) crosses t-level ``k`` (an h cut
        line).
    face : (P,) int
        The mesh face each point lies in.
    bary : (P, 3) float
        Its barycentric coordinates in that face.
    snapped : (P,) bool
        Points that fell (by rounding) just outside the conformal image of a boundary and were moved
        to the nearest point of the image.
    """

    points: np.ndarray
    pid: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    snapped: np.ndarray


def _count_le(x, levels, periodic):
    """Global index count of levels <= x (periodic levels repeat with period 1)."""
    n = len(levels)
    if periodic:
        fl = np.floor(x)
        return fl.astype(np.int64) * n + np.searchsorted(levels, x - fl, side="right")
    return np.searchsorted(levels, x, side="right").astype(np.int64)


def _value(g, levels, periodic):
    n = len(levels)
    if periodic:
        return levels[np.mod(g, n)] + np.floor_divide(g, n)
    return levels[g]


def _bary2(p, a, b, c):
    """Barycentric coordinates of 2D points ``p`` in triangles ``(a, b, c)`` (all (k, 2))."""
    v0, v1, v2 = b - a, c - a, p - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    den = np.where(np.abs(den) < 1e-300, 1e-300, den)
    l1 = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
    l2 = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
    return np.stack([1 - l1 - l2, l1, l2], axis=1)


def _closest_in_triangles_2d(p, a, b, c):
    """Distance and barycentric coordinates of the closest point of each 2D triangle to ``p``."""
    return _closest_by_edges(p, a, b, c, _bary2(p, a, b, c))


def _closest_by_edges(p, a, b, c, lam):
    """Closest point of each triangle ``(a, b, c)`` to ``p`` (2D or 3D, row by row), given ``lam``,
    the barycentrics of ``p``'s projection into the triangle's plane: the projection itself where
    it falls inside (distance 0 in the plane), else the nearest point on the nearest edge.

    Returns ``(d, lam)``: the in-plane distance and the closest point's barycentrics."""
    inside = lam.min(axis=1) >= 0
    best_d = np.where(inside, 0.0, np.inf)
    best = np.where(inside[:, None], lam, 0.0)
    for i, (x, y) in enumerate(((a, b), (b, c), (c, a))):
        e = y - x
        u = np.clip(np.einsum("ij,ij->i", p - x, e) / np.maximum(np.einsum("ij,ij->i", e, e), 1e-300), 0, 1)
        q = x + u[:, None] * e
        d = np.linalg.norm(p - q, axis=1)
        better = (~inside) & (d < best_d)
        lam_e = np.zeros_like(lam)
        lam_e[:, i] = 1 - u
        lam_e[:, (i + 1) % 3] = u
        best = np.where(better[:, None], lam_e, best)
        best_d = np.where(better, d, best_d)
    return best_d, best


def locate_crossings(V, F, st, frame: StripFrame, levels_s, levels_t) -> Crossings:
    """Find every crossing of an s-level with a t-level on the mesh.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    st : (m, 3, 2) float
        Strip-frame coordinates of the face corners (:func:`geometry.strips.st_coordinates`).
    frame : StripFrame
    levels_s : (Js,) float
        The v family's cut lines (in ``[0, 1)`` when ``s`` is periodic, increasing).
    levels_t : (Kt,) float
        The h family's cut lines.

    Returns
    -------
    crossings : Crossings
    """
    ls = np.asarray(levels_s, float)
    lt = np.asarray(levels_t, float)
    ps, pt = frame.periodic_s, frame.periodic_t
    for lv, per in ((ls, ps), (lt, pt)):
        if np.any(np.diff(lv) <= 0) or (per and (lv[0] < 0 or lv[-1] >= 1)):
            raise InputError("cut-line levels must increase (and lie in [0, 1) for a closed family)")
    Js, Kt = len(ls), len(lt)
    s, t = st[:, :, 0], st[:, :, 1]
    span = max(float(np.ptp(s)), float(np.ptp(t)), 1e-12)
    eps = 1e-9 * span
    s_lo, s_hi = _count_le(s.min(1) - eps, ls, ps), _count_le(s.max(1) + eps, ls, ps)
    t_lo, t_hi = _count_le(t.min(1) - eps, lt, pt), _count_le(t.max(1) + eps, lt, pt)
    ns = np.maximum(s_hi - s_lo, 0)
    nt = np.maximum(t_hi - t_lo, 0)
    cnt = ns * nt
    faces = np.nonzero(cnt)[0]
    c = cnt[faces]
    f = np.repeat(faces, c)
    r = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
    nt_f = nt[f]
    gs = s_lo[f] + r // nt_f
    gt = t_lo[f] + r % nt_f
    p = np.stack([_value(gs, ls, ps), _value(gt, lt, pt)], axis=1)
    lam = _bary2(p, st[f, 0], st[f, 1], st[f, 2])
    score = lam.min(axis=1)
    keep = score >= -1e-9
    f, gs, gt, lam, score = f[keep], gs[keep], gt[keep], lam[keep], score[keep]
    j = np.mod(gs, Js) if ps else gs
    k = np.mod(gt, Kt) if pt else gt
    key = j * Kt + k
    order = np.lexsort((-score, key))
    key, first = np.unique(key[order], return_index=True)
    sel = order[first]
    face = np.full(Js * Kt, -1, np.int64)
    bary = np.zeros((Js * Kt, 3))
    face[key] = f[sel]
    bary[key] = np.clip(lam[sel], 0, 1)
    snapped = face < 0
    missing = np.nonzero(snapped)[0]
    if len(missing):
        face[missing], bary[missing] = _snap(missing // Kt, missing % Kt, F, st, ls, lt, ps, pt)
    bary /= bary.sum(axis=1, keepdims=True)
    points = np.einsum("pc,pcd->pd", bary, V[F[face]])
    pid = np.arange(Js * Kt).reshape(Js, Kt)
    return Crossings(points, pid, face, bary, snapped)


def _snap(j, k, F, st, ls, lt, ps, pt):
    """Nearest point of the conformal image (boundary faces) for crossings outside it."""
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    code = E[:, 0] * (F.max() + 1) + E[:, 1]
    uniq, inv, counts = np.unique(code, return_inverse=True, return_counts=True)
    on_bnd = (counts[inv] == 1).reshape(3, -1).any(axis=0)
    cand = np.nonzero(on_bnd)[0]
    if len(cand) == 0:
        cand = np.arange(len(F))
    target = np.stack([ls[j], lt[k]], axis=1).astype(float)
    out_f = np.empty(len(j), np.int64)
    out_b = np.empty((len(j), 3))
    tri = st[cand]
    centre = tri.mean(axis=1)
    chunk = max(1, 2_000_000 // max(len(cand), 1))
    for a in range(0, len(j), chunk):
        q = target[a:a + chunk]
        Q = np.repeat(q[:, None, :], len(cand), axis=1)
        if ps:
            Q[:, :, 0] += np.round(centre[None, :, 0] - Q[:, :, 0])
        if pt:
            Q[:, :, 1] += np.round(centre[None, :, 1] - Q[:, :, 1])
        n = Q.shape[0]
        T = np.broadcast_to(tri[None], (n,) + tri.shape).reshape(-1, 3, 2)
        d, lam = _closest_in_triangles_2d(Q.reshape(-1, 2), T[:, 0], T[:, 1], T[:, 2])
        d = d.reshape(n, -1)
        best = d.argmin(axis=1)
        out_f[a:a + n] = cand[best]
        out_b[a:a + n] = lam.reshape(n, len(cand), 3)[np.arange(n), best]
    return out_f, out_b


def cell_corners(pid, periodic_s: bool, periodic_t: bool) -> np.ndarray:
    """Corner point ids of every crossing cell.

    Returns
    -------
    C : (n_v, n_h, 4) int
        ``C[j, k]`` = points ``(j, k), (j+1, k), (j+1, k+1), (j, k+1)`` (indices wrap for a closed
        family): the cell between v cut lines ``j, j+1`` and h cut lines ``k, k+1``, i.e. where v strip
        ``j`` crosses h strip ``k``. Counter-clockwise in the ``(s, t)`` plane.
    """
    Js, Kt = pid.shape
    nv = Js if periodic_s else Js - 1
    nh = Kt if periodic_t else Kt - 1
    j = np.arange(nv)
    k = np.arange(nh)
    j1 = (j + 1) % Js
    k1 = (k + 1) % Kt
    J, K = np.meshgrid(j, k, indexing="ij")
    J1, K1 = np.meshgrid(j1, k1, indexing="ij")
    return np.stack([pid[J, K], pid[J1, K], pid[J1, K1], pid[J, K1]], axis=-1)


def nonplanarity(Q):
    """Relative distance between the two diagonals of each quad (0 for a planar quad).

    Parameters
    ----------
    Q : (n, 4, 3) float

    Returns
    -------
    rel : (n,) float
        Distance between the lines of the diagonals divided by their mean length.
    """
    d1 = Q[:, 2] - Q[:, 0]
    d2 = Q[:, 3] - Q[:, 1]
    n = np.cross(d1, d2)
    nn = np.linalg.norm(n, axis=1)
    dist = np.abs(np.einsum("ij,ij->i", Q[:, 1] - Q[:, 0], n)) / np.maximum(nn, 1e-300)
    mean = 0.5 * (np.linalg.norm(d1, axis=1) + np.linalg.norm(d2, axis=1))
    return np.where(nn > 1e-300, dist / np.maximum(mean, 1e-300), 0.0)


def fold_diagonal(Q, surface=None) -> np.ndarray:
    """Which diagonal each quad folds along: True for 0-2, False for 1-3.

    Parameters
    ----------
    Q : (n, 4, 3) float
    surface : MeshDistance, optional
        With the mesh, the fold whose diagonal lies nearer the surface (a quad folded the other way
        would bulge away from it); without, or where both are as near, the shorter diagonal.
    """
    d02 = np.linalg.norm(Q[:, 2] - Q[:, 0], axis=1)
    d13 = np.linalg.norm(Q[:, 3] - Q[:, 1], axis=1)
    shorter = d02 <= d13
    if surface is None or len(Q) == 0:
        return shorter
    m = np.concatenate([0.5 * (Q[:, 0] + Q[:, 2]), 0.5 * (Q[:, 1] + Q[:, 3])])
    dist = surface(m)
    a, b = dist[:len(Q)], dist[len(Q):]
    tie = np.abs(a - b) <= 1e-3 * np.maximum(np.minimum(d02, d13), 1e-300)
    return np.where(tie, shorter, a < b)


class MeshDistance:
    """Distance from points to a mesh, with the search structure built once.

    Open3D's bounding-volume hierarchy (:meth:`geometry.raycast.RayScene.nearest_faces`) finds
    the nearest face of each point; the distance to that face is then computed in float64
    (:func:`point_triangle_distance`), so it is exact up to which of two faces within float32
    rounding of each other is taken. A face with no area (a quad that is a triangle folds into one
    and a line) is not a plane: it is left out of the hierarchy and measured as the segment it is.
    """

    def __init__(self, V, F):
        V = np.asarray(V, float)
        F = np.asarray(F, np.int64)
        if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
            raise InputError(f"a distance to a mesh needs faces F (m, 3) with m > 0, got {F.shape}")
        self.A, self.B, self.C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        ab, ac = self.B - self.A, self.C - self.A
        n2 = (np.cross(ab, ac) ** 2).sum(axis=1)
        flat = n2 <= 1e-24 * np.maximum((ab * ab).sum(axis=1) + (ac * ac).sum(axis=1), 1e-300) ** 2
        self._faces = np.flatnonzero(~flat)
        self._scene = RayScene(V, F[self._faces]) if len(self._faces) else None
        # a flat face is the segment between its two farthest corners
        P3 = np.stack([self.A[flat], self.B[flat], self.C[flat]], axis=1)
        pairs = np.array([[0, 1], [1, 2], [2, 0]])
        L = np.linalg.norm(P3[:, pairs[:, 0]] - P3[:, pairs[:, 1]], axis=2)
        far = pairs[np.argmax(L, axis=1)] if len(P3) else np.zeros((0, 2), np.int64)
        rows = np.arange(len(P3))
        self._seg0, self._seg1 = P3[rows, far[:, 0]], P3[rows, far[:, 1]]
        self._seg_tree = cKDTree(0.5 * (self._seg0 + self._seg1)) if len(P3) else None

    def __call__(self, points):
        points = np.asarray(points, float).reshape(-1, 3)
        d = np.full(len(points), np.inf)
        if len(points) == 0:
            return d
        if self._scene is not None:
            f = self._faces[self._scene.nearest_faces(points)]
            d = point_triangle_distance(points, self.A[f], self.B[f], self.C[f])
        if self._seg_tree is not None:
            k = min(4, len(self._seg0))
            _, idx = self._seg_tree.query(points, k=k)
            idx = idx.reshape(len(points), k)
            for c in range(k):
                x, e = self._seg0[idx[:, c]], self._seg1[idx[:, c]] - self._seg0[idx[:, c]]
                u = np.clip(((points - x) * e).sum(axis=1) / np.maximum((e * e).sum(axis=1), 1e-300), 0, 1)
                d = np.minimum(d, np.linalg.norm(points - x - u[:, None] * e, axis=1))
        return d


def quad_triangles(Q, diag02=None):
    """The two triangles each quad folds into.

    Returns
    -------
    T : (n, 2, 3, D) float
    """
    if diag02 is None:
        diag02 = fold_diagonal(Q)
    a = np.where(diag02[:, None, None], Q[:, [0, 1, 2]], Q[:, [0, 1, 3]])
    b = np.where(diag02[:, None, None], Q[:, [0, 2, 3]], Q[:, [1, 2, 3]])
    return np.stack([a, b], axis=1)


def quad_areas(Q, diag02=None):
    """Area of each folded quad (the paper it takes), ``(n,)``."""
    T = quad_triangles(Q, diag02)
    e1 = T[:, :, 1] - T[:, :, 0]
    e2 = T[:, :, 2] - T[:, :, 0]
    if Q.shape[-1] == 2:
        cr = np.abs(e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0])
    else:
        cr = np.linalg.norm(np.cross(e1, e2), axis=-1)
    return 0.5 * cr.sum(axis=1)


def point_triangle_distance(P, A, B, C):
    """Exact distance from 3D points to triangles (row by row), ``(k,)``."""
    ab, ac, ap = B - A, C - A, P - A
    n = np.cross(ab, ac)
    nn = np.maximum((n * n).sum(axis=1), 1e-300)
    # Barycentrics of the projection onto the triangle's plane.
    l1 = (np.cross(ap, ac) * n).sum(axis=1) / nn
    l2 = (np.cross(ab, ap) * n).sum(axis=1) / nn
    d = np.abs((ap * n).sum(axis=1)) / np.sqrt(nn)
    out = np.nonzero((l1 < 0) | (l2 < 0) | (l1 + l2 > 1))[0]
    if len(out):
        # Outside the triangle's prism: the nearest point is on an edge.
        Po, best = P[out], np.full(len(out), np.inf)
        for p0, p1 in ((A, B), (B, C), (C, A)):
            x, e = p0[out], p1[out] - p0[out]
            u = np.clip(((Po - x) * e).sum(axis=1) / np.maximum((e * e).sum(axis=1), 1e-300), 0, 1)
            r = Po - x - u[:, None] * e
            best = np.minimum(best, (r * r).sum(axis=1))
        d[out] = np.sqrt(best)
    return d


def distance_to_mesh(V, F, points):
    """Distance from points to the mesh ``(V, F)`` (see :class:`MeshDistance`).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    points : (p, 3) float

    Returns
    -------
    d : (p,) float
    """
    return MeshDistance(V, F)(points)


def closest_point_triangle(P, A, B, C):
    """Closest point of each 3D triangle to each point (row by row), with its barycentrics.

    Returns
    -------
    X : (k, 3) float
    lam : (k, 3) float
        ``X = lam[:, 0] A + lam[:, 1] B + lam[:, 2] C``.
    """
    ab, ac = B - A, C - A
    n = np.cross(ab, ac)
    nn = np.maximum(np.einsum("ij,ij->i", n, n), 1e-300)
    ap = P - A
    # Barycentrics of the projection onto the plane.
    l1 = np.einsum("ij,ij->i", np.cross(ap, ac), n) / nn
    l2 = np.einsum("ij,ij->i", np.cross(ab, ap), n) / nn
    lam = np.stack([1 - l1 - l2, l1, l2], axis=1)
    _, best = _closest_by_edges(P, A, B, C, lam)
    X = best[:, :1] * A + best[:, 1:2] * B + best[:, 2:] * C
    return X, best
