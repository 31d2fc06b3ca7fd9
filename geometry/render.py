"""Headless previews of a mesh: an orthographic ray-cast view, shaded, coloured per face, per
vertex or by a checkerboard of conformal coordinates, written as PNG.

Rays go through :mod:`geometry.raycast` (Open3D's RaycastingScene, no display needed). The view
looks along the mesh's thinnest principal axis from the side most faces turn to, so a face scan
is seen from the front and a torus from above.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .files import atomic_path

__all__ = ["view_frame", "render_png", "checker_colors"]

_LIGHT = np.array([0.35, 0.45, 1.0])


def view_frame(V, F):
    """Camera frame of the default view: ``(centre (3,), right (3,), up (3,), forward (3,))``."""
    V = np.asarray(V, dtype=np.float64)
    used = np.unique(np.asarray(F).reshape(-1))
    P = V[used]
    centre = 0.5 * (P.min(0) + P.max(0))
    _, _, Vt = np.linalg.svd(P - P.mean(0), full_matrices=False)
    right, up, fwd = Vt[0], Vt[1], Vt[2]
    T = V[F]
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])  # area-weighted normals
    if n.sum(0) @ fwd > 0:   # look at the side the surface faces: forward against the normals
        fwd = -fwd
    right = np.cross(up, fwd)  # keep a right-handed image frame
    if np.cross(right, up) @ fwd < 0:
        right = -right
    return centre, right, up, fwd


def checker_colors(uv, checks=8, colors=((235, 235, 235), (190, 40, 40))):
    """Colour of each point of a checkerboard with ``checks`` squares per unit of ``uv``."""
    uv = np.asarray(uv)
    parity = (np.floor(uv.real * checks) + np.floor(uv.imag * checks)).astype(np.int64) % 2
    return np.asarray(colors, np.float64)[parity]


def render_png(path, V, F, *, face_colors=None, vertex_colors=None, uv=None, checks=8,
               width=800, height=800, frame=None):
    """Render a shaded view of the mesh to a PNG file (atomically).

    Parameters
    ----------
    path : str or os.PathLike
    V : (n, 3) float
    F : (m, 3) int
    face_colors : (m, 3) float in [0, 255], optional
    vertex_colors : (n, 3) float in [0, 255], optional
        Interpolated over each face.
    uv : (m, 3) complex, optional
        Per-corner conformal coordinates: colour by a checkerboard of them, evaluated per pixel.
    checks : int
        Checkerboard squares per unit of ``uv``.
    width, height : int
        Image size in pixels.
    frame : tuple, optional
        ``(centre, right, up, forward)`` from :func:`view_frame` (default: computed).

    Returns
    -------
    path : pathlib.Path
    """
    import cv2

    from .raycast import RayScene

    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    centre, right, up, fwd = view_frame(V, F) if frame is None else frame
    P = V[np.unique(F)] - centre
    half_w = np.abs(P @ right).max() * 1.05
    half_h = np.abs(P @ up).max() * 1.05
    s = max(half_w / width, half_h / height) * 2  # model units per pixel
    depth = np.abs(P @ fwd).max() * 2 + 1.0
    j, i = np.meshgrid(np.arange(width), np.arange(height))
    x = (j + 0.5 - width / 2) * s
    y = (height / 2 - (i + 0.5)) * s
    origins = centre + x.reshape(-1, 1) * right + y.reshape(-1, 1) * up - depth * fwd
    dirs = np.broadcast_to(fwd, origins.shape)
    scene = RayScene(V, F)
    _, face, bary = scene.cast(origins, dirs)
    hit = face >= 0
    img = np.full((height * width, 3), 255.0)
    f = face[hit]
    b = np.stack([1 - bary[hit, 0] - bary[hit, 1], bary[hit, 0], bary[hit, 1]], 1)
    if uv is not None:
        z = np.einsum("pk,pk->p", b, np.asarray(uv)[f])
        base = checker_colors(z, checks)
    elif vertex_colors is not None:
        base = np.einsum("pk,pkc->pc", b, np.asarray(vertex_colors, np.float64)[F[f]])
    elif face_colors is not None:
        base = np.asarray(face_colors, np.float64)[f]
    else:
        base = np.full((len(f), 3), 200.0)
    n = scene.face_normals[f]
    light = _LIGHT[0] * right + _LIGHT[1] * up - _LIGHT[2] * fwd
    light /= np.linalg.norm(light)
    shade = 0.3 + 0.7 * np.abs(n @ light)  # two-sided: back faces of open scans stay visible
    img[hit] = base * shade[:, None]
    img = np.clip(img, 0, 255).astype(np.uint8).reshape(height, width, 3)
    path = Path(path)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), img[:, :, ::-1]):
            raise OSError(f"could not write {path}")
    return path
