"""Pictures of a job, for a person who would rather look than read.

:func:`ensure_pictures` lists the PNGs the stages wrote and renders, headless, those that are
missing: the scan views (the point clouds, one colour per view), the mesh, the strips on the
surface, the sheets (their G-code tool paths: what the laser will actually do) and a weave preview
(which family lies on top at each crossing). Renders go to ``JOB/pictures/``.

Rendering is ray casting through :mod:`geometry.raycast` (Open3D's RaycastingScene, no display) and
numpy z-buffering for points; images are written with OpenCV, atomically.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from geometry.files import atomic_path

log = logging.getLogger(__name__)

PICTURES_DIR = "pictures"

#: Pictures a stage may write itself (glob patterns in the job folder) and what they show.
STAGE_PICTURES = [
    ("views/*/quality.png", "scan quality"),
    ("*.png", "job"),
    ("foliate/*.png", "foliation"),
    ("sheets/*.png", "sheet"),
]

_PALETTE = np.array([
    [230, 159, 0], [86, 180, 233], [0, 158, 115], [240, 228, 66], [0, 114, 178], [213, 94, 0],
    [204, 121, 167], [120, 120, 120], [170, 68, 153], [68, 170, 153]], dtype=np.float64) / 255.0


# --- cameras and rendering ----------------------------------------------------------------------
def _camera(center, radius, *, size, direction=(1.0, -1.6, 0.9), fov_deg=30.0):
    """Pixel rays of a perspective camera looking at ``center`` from ``direction``."""
    w, h = size
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    dist = radius / np.sin(np.radians(fov_deg) / 2) * 0.9
    eye = np.asarray(center, float) + d * dist
    forward = -d
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    f = 0.5 * h / np.tan(np.radians(fov_deg) / 2)
    return eye, forward, right, up, f


def _rays(camera, size):
    eye, forward, right, up, f = camera
    w, h = size
    u, v = np.meshgrid(np.arange(w) + 0.5 - w / 2, np.arange(h) + 0.5 - h / 2)
    dirs = forward[None, :] * f + u.reshape(-1, 1) * right[None, :] - v.reshape(-1, 1) * up[None, :]
    return eye, dirs / np.linalg.norm(dirs, axis=1, keepdims=True)


def render_mesh(V, F, *, face_colors=None, size=(800, 600), direction=(1.0, -1.6, 0.9)) -> np.ndarray:
    """Shade the mesh ``(V, F)`` seen from ``direction``; return an ``(h, w, 3)`` uint8 RGB image.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    face_colors : (m, 3) float in [0, 1], optional
        A colour per face (clay grey by default).
    """
    from geometry.raycast import RayScene

    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    lo, hi = V.min(0), V.max(0)
    center, radius = (lo + hi) / 2, np.linalg.norm(hi - lo) / 2
    camera = _camera(center, radius, size=size, direction=direction)
    eye, dirs = _rays(camera, size)
    scene = RayScene(V, F)
    _, face, _ = scene.cast(eye[None, :], dirs)
    hit = face >= 0
    normals = scene.face_normals[face[hit]]
    light = -camera[1] + 0.6 * camera[3]  # from the camera, a little from above
    light /= np.linalg.norm(light)
    shade = 0.25 + 0.75 * np.abs(normals @ light)
    colors = np.full((len(F), 3), 0.78) if face_colors is None else np.asarray(face_colors, float)
    img = np.ones((len(dirs), 3))
    img[hit] = colors[face[hit]] * shade[:, None]
    w, h = size
    return (np.clip(img, 0, 1).reshape(h, w, 3) * 255).astype(np.uint8)


def render_points(P, colors, *, size=(800, 600), direction=(1.0, -1.6, 0.9), bounds=None) -> np.ndarray:
    """Splat points ``P (n, 3)`` with ``colors (n, 3)`` in [0, 1] (nearest wins); RGB uint8 image."""
    P = np.asarray(P, float)
    lo, hi = (P.min(0), P.max(0)) if bounds is None else bounds
    center, radius = (lo + hi) / 2, np.linalg.norm(hi - lo) / 2
    eye, forward, right, up, f = _camera(center, radius, size=size, direction=direction)
    rel = P - eye
    z = rel @ forward
    w, h = size
    ok = z > 1e-6
    x = np.floor(rel[ok] @ right / z[ok] * f + w / 2).astype(np.int64)
    y = np.floor(-(rel[ok] @ up) / z[ok] * f + h / 2).astype(np.int64)
    c, z = np.asarray(colors, float)[ok], z[ok]
    img = np.ones((h, w, 3))
    order = np.argsort(-z)  # far first, so near points overwrite them
    for dx in (0, 1):
        for dy in (0, 1):
            xx, yy = x[order] + dx, y[order] + dy
            inside = (xx >= 0) & (xx < w) & (yy >= 0) & (yy < h)
            img[yy[inside], xx[inside]] = c[order][inside]
    return (img * 255).astype(np.uint8)


def write_png(path, rgb: np.ndarray) -> Path:
    """Write an RGB uint8 image as PNG, atomically."""
    import cv2

    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(rgb[:, :, ::-1])):
            raise OSError(f"OpenCV could not write {path}")
    return Path(path)


# --- the job's pictures -------------------------------------------------------------------------
def existing_pictures(job_dir) -> list[dict]:
    """PNGs the stages wrote in the job folder (not in staging folders), as ``{path, what, by}``."""
    job_dir = Path(job_dir)
    found, seen = [], set()
    for pattern, what in STAGE_PICTURES:
        for path in sorted(job_dir.glob(pattern)):
            if path in seen or any(part.startswith(".") for part in path.relative_to(job_dir).parts):
                continue
            seen.add(path)
            # a view's pictures are named by their view (views/03/quality.png: "view 03")
            name = f"view {path.parent.name}" if pattern.startswith("views/") else path.stem
            found.append({"path": str(path), "what": f"{what}: {name}", "by": "stage"})
    return found


def ensure_pictures(job, *, say=None, size=(800, 600)) -> list[dict]:
    """List the job's pictures and render the missing kinds; return ``[{path, what, by}]``.

    A picture that cannot be made (its inputs are missing because the job stopped early) is left
    out and said so; pictures never fail a job.
    """
    job_dir = Path(job.dir)
    out = job_dir / PICTURES_DIR
    pictures = existing_pictures(job_dir)
    have = {Path(p["path"]).relative_to(job_dir).as_posix() for p in pictures}
    makers = [
        ("scan views", "scan_views.png", _scan_views, lambda: True),
        ("mesh", "mesh.png", _mesh, lambda: "mesh.png" not in have),
        ("strips on the surface", "strips_on_surface.png", _strips_on_surface,
         lambda: "foliate/strips.png" not in have),
        ("weave preview", "weave.png", _weave, lambda: True),
        ("sheet tool paths", None, _sheets, lambda: not any(h.startswith("sheets/") for h in have)),
    ]
    for what, name, make, missing in makers:
        if not missing():
            continue
        try:
            made = make(job_dir, out, size) if name is None else make(job_dir, out / name, size)
        except FileNotFoundError as exc:
            if say:
                say(f"picture '{what}' not made: {exc}")
            continue
        except Exception as exc:  # a picture is never worth failing a finished job for
            log.exception("rendering %s failed", what)
            if say:
                say(f"picture '{what}' not made: {type(exc).__name__}: {exc}")
            continue
        for path in ([made] if isinstance(made, Path) else made or []):
            pictures.append({"path": str(path), "what": what if name else f"{what}: {path.stem}",
                             "by": "rendered"})
    return pictures


def _need(path: Path) -> Path:
    if not path.exists():
        raise FileNotFoundError(f"{path.name} is not there")
    return path


def _scan_views(job_dir: Path, path: Path, size):
    from geometry.open3d_cloud import read_cloud

    clouds = sorted(job_dir.glob("views/*/cloud.ply"))
    if not clouds:
        raise FileNotFoundError("no views/*/cloud.ply")
    points, colors = [], []
    for k, cloud in enumerate(clouds):
        P = np.asarray(read_cloud(cloud)["points"], float)
        step = max(1, len(P) // 40000)
        points.append(P[::step])
        colors.append(np.broadcast_to(_PALETTE[k % len(_PALETTE)], (len(P[::step]), 3)))
    P, C = np.concatenate(points), np.concatenate(colors)
    return write_png(path, render_points(P, C, size=size))


def _mesh(job_dir: Path, path: Path, size):
    from geometry.mesh_io import read_mesh

    V, F = read_mesh(_need(job_dir / "mesh.ply"))
    return write_png(path, render_mesh(V, F, size=size))


def _strip_quads(job_dir: Path):
    data = json.loads(_need(job_dir / "foliate" / "strips.json").read_text())
    return data["strips"]


def _quads_mesh(strips, family, color_of):
    V, F, colors = [], [], []
    for i, strip in enumerate(s for s in strips if s.get("family") == family):
        for k, quad in enumerate(strip.get("quads3d", [])):
            base = len(V) * 4
            V.append(np.asarray(quad, float))
            F.extend([[base, base + 1, base + 2], [base, base + 2, base + 3]])
            colors.extend([color_of(i, k, strip)] * 2)
    if not V:
        return None
    return np.concatenate(V), np.asarray(F), np.asarray(colors)


def _strips_on_surface(job_dir: Path, path: Path, size):
    strips = _strip_quads(job_dir)
    h = np.array([0.90, 0.55, 0.20])
    v = np.array([0.25, 0.50, 0.85])
    images = []
    for family, base in (("h", h), ("v", v)):
        mesh = _quads_mesh(strips, family, lambda i, k, s, base=base: base * (1.0 if i % 2 else 0.7))
        if mesh is not None:
            images.append(render_mesh(mesh[0], mesh[1], face_colors=mesh[2], size=size))
    if not images:
        raise FileNotFoundError("strips.json holds no quads")
    return write_png(path, np.concatenate(images, axis=1))


def _weave(job_dir: Path, path: Path, size):
    """Both families' strips as they will lie when woven: at each crossing the strip on top is lifted.

    Every quad of every strip is drawn, the horizontal family orange and the vertical one blue,
    alternate strips a shade darker. Each quad takes the over/under of its strip's nearest crossing
    and is moved off the surface (along the mesh normal) if it goes over and into it if it goes
    under, so the renderer shows the top strip: a plain weave reads as a checkerboard of the two
    colours; the alternating shades tell neighbouring strips of one family apart.
    """
    from scipy.spatial import cKDTree

    from geometry.mesh_io import read_mesh

    strips = _strip_quads(job_dir)
    V, F = read_mesh(_need(job_dir / "mesh.ply"))
    face_normals = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    face_normals /= np.linalg.norm(face_normals, axis=1, keepdims=True) + 1e-300
    surface = cKDTree(V[F].mean(axis=1))
    # Planar quads sag off a curved surface by up to about 1% of the diagonal: lift by more than that.
    lift = 0.012 * float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    base = {"h": np.array([0.90, 0.55, 0.20]), "v": np.array([0.25, 0.50, 0.85])}
    quads, colors, offsets = [], [], []
    index = {"h": 0, "v": 0}
    for strip in strips:
        family = strip.get("family")
        q3 = np.asarray(strip.get("quads3d") or [], float).reshape(-1, 4, 3)
        if family not in base or not len(q3):
            continue
        shade = base[family] * (1.0 if index[family] % 2 else 0.72)
        index[family] += 1
        centres = q3.mean(axis=1)
        crossings = strip.get("crossings") or []
        if crossings:
            at = np.asarray([c["at3d"] for c in crossings], float)
            over = np.asarray([bool(c.get("over")) for c in crossings])
            is_over = over[cKDTree(at).query(centres)[1]]
        else:
            is_over = np.zeros(len(q3), bool)
        # Offsets per corner, so neighbouring quads of one strip that share corners stay joined.
        corner_normals = face_normals[surface.query(q3.reshape(-1, 3))[1]].reshape(-1, 4, 3)
        sign = np.where(is_over, 1.0, -1.0)[:, None, None]
        quads.append(q3)
        offsets.append(sign * lift * corner_normals)
        colors.append(np.repeat(shade[None, :], len(q3), axis=0))
    if not quads:
        raise FileNotFoundError("strips.json holds no quads")
    Q = np.concatenate(quads) + np.concatenate(offsets)
    colors = np.concatenate(colors)
    n = len(Q)
    QV = Q.reshape(-1, 3)
    first = 4 * np.arange(n)
    QF = np.concatenate([np.stack([first, first + 1, first + 2], 1), np.stack([first, first + 2, first + 3], 1)])
    QC = np.concatenate([colors, colors])
    return write_png(path, render_mesh(QV, QF, face_colors=QC, size=size))


def gcode_paths(text: str):
    """Segments of a G-code program: ``[(x0, y0, x1, y1, laser_on)]`` in absolute mm, burning where
    a G1 runs with the laser on at a power above 0 (:mod:`fabricate.gcode_reader` reads the lines)."""
    from fabricate.gcode_reader import GcodeReader

    reader = GcodeReader()
    state = reader.state
    segments = []
    for block in reader.blocks(text):
        if block.has("X") or block.has("Y"):
            burn = state.laser_on and state.motion == 1 and (state.power or 0.0) > 0
            segments.append((block.start[0], block.start[1], state.position[0], state.position[1], bool(burn)))
    return segments


def render_toolpath(text: str, *, bed=None, scale=1.5) -> np.ndarray:
    """Draw a G-code program: burns dark, travels light; RGB uint8 image of the bed."""
    import cv2

    segs = gcode_paths(text)
    xs = [s[0] for s in segs] + [s[2] for s in segs] or [0.0, 1.0]
    ys = [s[1] for s in segs] + [s[3] for s in segs] or [0.0, 1.0]
    width, height = bed or (max(xs) + 5, max(ys) + 5)
    w, h = int(width * scale) + 1, int(height * scale) + 1
    img = np.full((h, w, 3), 255, np.uint8)
    for x0, y0, x1, y1, burn in segs:
        p0 = (int(round(x0 * scale)), int(round(h - 1 - y0 * scale)))
        p1 = (int(round(x1 * scale)), int(round(h - 1 - y1 * scale)))
        if burn:
            cv2.line(img, p0, p1, (20, 20, 20), 1, cv2.LINE_AA)
        else:
            cv2.line(img, p0, p1, (170, 200, 255), 1, cv2.LINE_AA)
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), (120, 120, 120), 1)
    return img


def _sheets(job_dir: Path, out: Path, size):
    files = sorted(job_dir.glob("sheets/*.gcode"))
    if not files:
        raise FileNotFoundError("no sheets/*.gcode")
    made = []
    for gcode in files:
        made.append(write_png(out / f"{gcode.stem}_toolpath.png", render_toolpath(gcode.read_text())))
    return made
