"""Headless picture of the woven surface: the mesh coloured by the strip family on top.

Rays are cast with :class:`geometry.raycast.RayScene` (Open3D, no display) from an orthographic
camera; each hit's strip-frame coordinates tell the crossing cell it lies in, and the cell is drawn
in the colour of the family that lies over there (h strips warm, v strips cool, alternating tones per
strip), with dark cut lines. So the picture shows the plain weave a person will build.
"""
from __future__ import annotations

import numpy as np

from .crossings import count_le

__all__ = ["render_weave"]

_H = np.array([[0.93, 0.62, 0.32], [0.98, 0.83, 0.55]])  # h strips: two warm tones
_V = np.array([[0.30, 0.50, 0.80], [0.55, 0.74, 0.93]])  # v strips: two cool tones


def _cell_index(x, levels, periodic, n_cells):
    g = count_le(x, levels, periodic) - 1
    if periodic:
        return np.mod(g, len(levels))
    return np.clip(g, 0, n_cells - 1)


def _view(scene, V, d, size):
    d = d / np.linalg.norm(d)
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    right = np.cross(d, up)
    right /= np.linalg.norm(right)
    up = np.cross(right, d)
    c = 0.5 * (V.min(0) + V.max(0))
    x = (V - c) @ right
    y = (V - c) @ up
    half = 1.05 * max(np.abs(x).max(), np.abs(y).max(), 1e-12)
    diag = float(np.linalg.norm(V.max(0) - V.min(0))) + 1.0
    px = (np.arange(size) + 0.5) / size * 2 - 1
    X, Y = np.meshgrid(px * half, -px * half)
    origins = c - 2 * diag * d + X.reshape(-1, 1) * right + Y.reshape(-1, 1) * up
    dirs = np.broadcast_to(d, origins.shape)
    t, face, bary = scene.cast(origins, dirs)
    shade = np.abs(scene.face_normals[np.maximum(face, 0)] @ d)
    return face, bary, shade


def _directions(V, F):
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    m = n.sum(axis=0)
    total = np.linalg.norm(n, axis=1).sum()
    if np.linalg.norm(m) > 0.3 * total:  # an open surface: face it, then from 40 degrees aside
        front = -m / np.linalg.norm(m)
        up = np.array([0.0, 0.0, 1.0]) if abs(front[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
        side = np.cross(front, up)
        side /= np.linalg.norm(side)
        a = np.radians(40)
        return (front, np.cos(a) * front + np.sin(a) * side)
    else:  # a closed surface: from two opposite sides
        d = np.array([-0.55, -0.75, -0.45])
        return (d, d * np.array([-1.0, -1.0, 1.0]))


def _render_quads(strip_set, size):
    """The paper model itself: every cell drawn with the quads of the strip on top there."""
    from .quads import quad_triangles
    from ..raycast import RayScene
    tris, cols = [], []
    for s in strip_set.strips:
        top = strip_set.over_h[s.quad_cell] if s.family == "h" else ~strip_set.over_h[s.quad_cell]
        if not top.any():
            continue
        T = quad_triangles(s.quads3d[top], s.diag02[top]).reshape(-1, 3, 3)
        pal = _H if s.family == "h" else _V
        tris.append(T)
        cols.append(np.repeat(pal[s.index % 2][None], len(T), axis=0))
    T = np.concatenate(tris)
    col = np.concatenate(cols)
    Vq = T.reshape(-1, 3)
    Fq = np.arange(len(Vq)).reshape(-1, 3)
    scene = RayScene(Vq, Fq)
    views = []
    for dd in _directions(strip_set.V, strip_set.F):
        face, bary, shade = _view(scene, Vq, dd, size)
        hit = face >= 0
        img = np.ones((size * size, 3))
        img[hit] = col[face[hit]] * (0.3 + 0.7 * shade[hit])[:, None]
        views.append(img.reshape(size, size, 3))
    return (np.clip(np.concatenate(views, axis=1), 0, 1) * 255).astype(np.uint8)


def render_weave(strip_set, *, size: int = 512) -> np.ndarray:
    """Two orthographic views of the surface with its strips (front and side for an open surface,
    two opposite sides for a closed one).

    Parameters
    ----------
    strip_set : geometry.strips.assembly.StripSet
    size : int
        Pixels per view side.

    Returns
    -------
    image : (size, 2 * size, 3) uint8, RGB
    """
    if strip_set.levels_s is None:
        return _render_quads(strip_set, size)
    V, F, st = strip_set.V, strip_set.F, strip_set.st
    fr = strip_set.frame
    from ..raycast import RayScene
    scene = RayScene(V, F)
    dirs = _directions(V, F)
    views = []
    for dd in dirs:
        face, bary, shade = _view(scene, V, dd, size)
        hit = face >= 0
        img = np.ones((size * size, 3))
        f = face[hit]
        b = bary[hit]
        w = np.stack([1 - b[:, 0] - b[:, 1], b[:, 0], b[:, 1]], axis=1)
        s = np.einsum("pc,pc->p", w, st[f, :, 0])
        t = np.einsum("pc,pc->p", w, st[f, :, 1])
        j = _cell_index(s, strip_set.levels_s, fr.periodic_s, strip_set.n_v)
        k = _cell_index(t, strip_set.levels_t, fr.periodic_t, strip_set.n_h)
        over = strip_set.over_h[j, k]
        col = np.where(over[:, None], _H[k % 2], _V[j % 2])
        # Darken near the cut lines: the fraction of the cell from its nearest side.
        def frac(x, levels, periodic, idx):
            lo = levels[idx]
            hi = np.where(idx + 1 < len(levels), levels[np.minimum(idx + 1, len(levels) - 1)],
                          levels[0] + 1 if periodic else levels[-1])
            xx = np.mod(x - lo, 1.0) + lo if periodic else x
            return np.minimum(np.abs(xx - lo), np.abs(hi - xx)) / np.maximum(hi - lo, 1e-12)
        near = (frac(s, strip_set.levels_s, fr.periodic_s, j) < 0.035) | \
               (frac(t, strip_set.levels_t, fr.periodic_t, k) < 0.035)
        col = np.where(near[:, None], col * 0.35, col)
        img[hit] = col * (0.3 + 0.7 * shade[hit])[:, None]
        views.append(img.reshape(size, size, 3))
    return (np.clip(np.concatenate(views, axis=1), 0, 1) * 255).astype(np.uint8)
