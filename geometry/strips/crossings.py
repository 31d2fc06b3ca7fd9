"""Quads at the crossings of the two families' cut lines, shared by both families.

The corners of every quad are the points of the surface where an h cut line (a level of ``t``)
crosses a v cut line (a level of ``s``). Each crossing is located once, by its label ``(j, k)`` (the
indices of its two levels, reduced modulo the periods), so the h strip and the v strip through a
crossing cell use the very same four 3D points.
The quads themselves are in :mod:`geometry.strips.quads`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..mesh_distance import closest_by_edges
from .frame import StripFrame

__all__ = ["Crossings", "locate_crossings", "locate_points", "cell_corners", "count_le", "bary2"]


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


def count_le(x, levels, periodic):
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


def bary2(p, a, b, c):
    """Barycentric coordinates of 2D points ``p`` in triangles ``(a, b, c)`` (all (k, 2))."""
    v0, v1, v2 = b - a, c - a, p - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    den = np.where(np.abs(den) < 1e-300, 1e-300, den)
    l1 = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
    l2 = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
    return np.stack([1 - l1 - l2, l1, l2], axis=1)


def _closest_in_triangles_2d(p, a, b, c):
    """Distance and barycentric coordinates of the closest point of each 2D triangle to ``p``."""
    return closest_by_edges(p, a, b, c, bary2(p, a, b, c))


def locate_crossings(V, F, st, frame: StripFrame, levels_s, levels_t) -> Crossings:
    """Find every crossing of an s-level with a t-level on the mesh.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    st : (m, 3, 2) float
        Strip-frame coordinates of the face corners (:func:`geometry.strips.frame.st_coordinates`).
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
    s_lo, s_hi = count_le(s.min(1) - eps, ls, ps), count_le(s.max(1) + eps, ls, ps)
    t_lo, t_hi = count_le(t.min(1) - eps, lt, pt), count_le(t.max(1) + eps, lt, pt)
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
    lam = bary2(p, st[f, 0], st[f, 1], st[f, 2])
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


def locate_points(V, F, st, frame: StripFrame, s, t, candidates: int = 24):
    """The surface points at given strip-frame coordinates ``(s[p], t[p])``.

    Each point is looked for in the ``candidates`` faces whose conformal centres are nearest (the
    coordinates wrap for a closed family); the face holding it, or else the one it lies closest
    to, gives its barycentric coordinates.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    st : (m, 3, 2) float
    frame : StripFrame
    s, t : (p,) float
        In ``[0, 1)`` along a closed family's coordinate.
    candidates : int

    Returns
    -------
    points : (p, 3) float
    face : (p,) int
    bary : (p, 3) float
    """
    from scipy.spatial import cKDTree

    q = np.stack([np.asarray(s, float), np.asarray(t, float)], axis=1)
    if len(q) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros((0, 3))
    per = np.array([frame.periodic_s, frame.periodic_t])
    centre = st.mean(axis=1)  # (m, 2), continuous within each face
    lo = np.minimum(centre.min(axis=0), q.min(axis=0))
    span = np.maximum(centre.max(axis=0), q.max(axis=0)) - lo + 1.0
    box = np.where(per, 1.0, 4.0 * span)  # a closed coordinate wraps; an open one never meets its box
    wrap = lambda x: np.where(per, np.mod(x, 1.0), x - lo)  # noqa: E731
    tree = cKDTree(np.mod(wrap(centre), box), boxsize=box)
    k = min(int(candidates), len(F))
    _, cand = tree.query(np.mod(wrap(q), box), k=k)
    cand = np.asarray(cand).reshape(len(q), k)
    Q = np.repeat(q[:, None, :], k, axis=1)  # each query in the frame of each candidate face
    Q = np.where(per, Q + np.round(centre[cand] - Q), Q)
    T = st[cand.ravel()]
    d, lam = _closest_in_triangles_2d(Q.reshape(-1, 2), T[:, 0], T[:, 1], T[:, 2])
    best = np.argmin(d.reshape(len(q), k), axis=1)
    rows = np.arange(len(q))
    face = cand[rows, best]
    bary = np.clip(lam.reshape(len(q), k, 3)[rows, best], 0.0, 1.0)
    bary /= bary.sum(axis=1, keepdims=True)
    return np.einsum("pc,pcd->pd", bary, V[F[face]]), face, bary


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
