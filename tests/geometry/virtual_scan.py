"""A virtual turntable scanner for the merge tests: known meshes, ray-cast views, known pose errors.

The ground truth is the mesh itself. Each view casts a pinhole camera's rays at the mesh from a
camera position around the turntable axis (z), keeps hits that are not grazing, adds depth noise
along the ray and a few outliers, and then stores the points the way the scanner does: in the
turntable frame as the scanner *believes* it to be, i.e. rotated by that view's turntable angle
error about the z axis. Every view has its own error, view 0 too, as in the project's simulator.
No data can tell one overall turn of the object about the turntable axis: registration puts the
result where the turntable's angles agree best, i.e. turned by the mean error. :func:`gauge`
gives that turn, so tests compare with the truth turned by it.

Ray casting uses Open3D's RaycastingScene directly: this is test code, and the package's own ray
caster belongs to the structured-light stage.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import open3d as o3d

from geometry.mesh_distance import distance_to_mesh
from tests.shared_data import shared_path


# --- meshes with known geometry and topology -------------------------------------------------

def _grid_faces(nu, nv):
    """Faces of an nu x nv grid periodic in both directions (a torus), counter-clockwise."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = i * nv + j
    b = ((i + 1) % nu) * nv + j
    c = ((i + 1) % nu) * nv + (j + 1) % nv
    d = i * nv + (j + 1) % nv
    return np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])


def _rot_x(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def torus(R=28.0, r=11.0, tilt=np.radians(35), nu=160, nv=64, bump=0.12):
    """A torus (genus 1) tilted off the turntable axis, so turning it changes it.

    With ``bump=0`` it is an exact torus of revolution: turning it about its own axis maps it onto
    itself, the case where ICP slides.
    """
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, nu, endpoint=False),
                       np.linspace(0, 2 * np.pi, nv, endpoint=False), indexing="ij")
    # a gentle bump breaks the torus's own symmetry, so registration has something to hold on to
    rr = r * (1 + bump * np.cos(3 * u) * np.sin(v))
    V = np.stack([(R + rr * np.cos(v)) * np.cos(u), (R + rr * np.cos(v)) * np.sin(u), rr * np.sin(v)], -1)
    V = V.reshape(-1, 3) @ _rot_x(tilt).T
    return V, _grid_faces(nu, nv).astype(np.int64)


def blob(radius=32.0, subdivisions=5):
    """A closed genus-0 blob: an icosphere with smooth, asymmetric bumps."""
    mesh = o3d.geometry.TriangleMesh.create_icosahedron(1.0).subdivide_loop(subdivisions)
    V = np.asarray(mesh.vertices, dtype=np.float64)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    x, y, z = V.T
    scale = 1 + 0.15 * np.sin(2 * x + 1) * np.cos(3 * y) + 0.1 * z * x + 0.08 * np.cos(4 * z)
    V = V * (radius * scale)[:, None] * np.array([1.0, 0.85, 0.75])
    return V, np.asarray(mesh.triangles, dtype=np.int64)


def lumpy(radius=30.0, subdivisions=5, bumps=14, seed=4):
    """A closed genus-0 blob without symmetries: a squashed sphere with bumps and dents of random
    sizes at random places (``seed`` fixes them).

    :func:`blob` is nearly an ellipsoid, turned onto itself by half turns about its axes: views
    registered from the geometry alone can land upside down on it. Here nothing does.
    """
    mesh = o3d.geometry.TriangleMesh.create_icosahedron(1.0).subdivide_loop(subdivisions)
    V = np.asarray(mesh.vertices, dtype=np.float64)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(bumps, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    height, width = rng.uniform(-0.12, 0.25, bumps), rng.uniform(0.15, 0.4, bumps)
    angle = np.arccos(np.clip(V @ centres.T, -1.0, 1.0))
    r = 1.0 + (height * np.exp(-(angle / width) ** 2)).sum(1)
    V = V * (radius * r)[:, None] * np.array([1.0, 0.8, 0.65])
    return V, np.asarray(mesh.triangles, dtype=np.int64)


def eight(size=80.0):
    """The shared genus-2 'eight' mesh, scaled to ``size`` mm across and centred."""
    from geometry.mesh_io import read_mesh
    V, F = read_mesh(shared_path("meshes", "eight.ply"))
    V = V - V.mean(0)
    V *= size / np.ptp(V, axis=0).max()
    # lie it at an angle so its symmetries are not the turntable's
    return V @ _rot_x(np.radians(30)).T, F


def on_turntable(mesh):
    """Move a mesh ``(V, F)`` to stand on the turntable: bottom at z = 0, centred near the axis."""
    V, F = mesh
    V = V - V.mean(0)
    V[:, 2] -= V[:, 2].min()
    return V + np.array([3.0, -2.0, 0.0]), F  # a little off the axis, like a real object


# --- scanning ---------------------------------------------------------------------------------

def _vertex_normals(V, F):
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], n)
    return N / np.linalg.norm(N, axis=1, keepdims=True)


def _look_at_rays(eye, target, width, height, f):
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    d = (forward[None, None] + ((u - width / 2) / f)[..., None] * right
         + ((v - height / 2) / f)[..., None] * down).reshape(-1, 3)
    return np.broadcast_to(eye, d.shape), d / np.linalg.norm(d, axis=1, keepdims=True)


def camera_positions(views, *, distance=260.0, elevations_deg=(30.0,), target=(0.0, 0.0, 25.0)):
    """Camera positions (true, in the object's frame) for ``views`` turntable angles.

    With several elevations the views cycle through them (e.g. above and below an object held
    on a spike), so 8 views with elevations (35, -35) see a closed object all round.
    """
    target = np.asarray(target, dtype=np.float64)
    angles = 2 * np.pi * np.arange(views) / views
    out = []
    for k, angle in enumerate(angles):
        e = np.radians(elevations_deg[k % len(elevations_deg)])
        # the turntable turns the object by +angle: in the object's frame the camera turns by -angle
        c = np.array([distance * np.cos(e), 0.0, distance * np.sin(e)])
        out.append(rot_z(-angle) @ c + target)
    return np.array(out), angles, target


def scan(V, F, *, views=8, rng, noise=0.03, angle_error_deg=2.0, outliers=0.002,
         elevations_deg=(30.0,), width=220, height=200, f=440.0, distance=260.0, target=None,
         colours=True):
    """Cast ``views`` views of the mesh (V, F) and return what the scanner would store.

    Parameters
    ----------
    noise : float
        Standard deviation of the depth noise along each ray (mm).
    angle_error_deg : float
        Each view's turntable angle error is uniform in [-a, a] degrees.

    Returns
    -------
    views : list of dict
        ``"points"``, ``"normals"``, ``"colors"``, ``"camera"`` (believed camera position),
        ``"angle"`` (believed turntable angle, rad), ``"angle_error"`` (rad, truth).
    seen_faces : (m,) bool
        Which triangles of the mesh any view hit (the area the views saw).
    """
    if target is None:
        target = (0.0, 0.0, float(V[:, 2].mean()))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)), o3d.core.Tensor(F.astype(np.uint32)))
    VN = _vertex_normals(V, F)
    cams, angles, target = camera_positions(views, distance=distance, elevations_deg=elevations_deg,
                                            target=target)
    errors = rng.uniform(-1, 1, views) * np.radians(angle_error_deg)
    seen = np.zeros(len(F), dtype=bool)
    out = []
    for k in range(views):
        origins, dirs = _look_at_rays(cams[k], target, width, height, f)
        rays = np.concatenate([origins, dirs], 1).astype(np.float32)
        hit = scene.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy().astype(np.float64)
        prim = hit["primitive_ids"].numpy().astype(np.int64)
        uv = hit["primitive_uvs"].numpy().astype(np.float64)
        ok = np.isfinite(t)
        t, prim, uv, d = t[ok], prim[ok], uv[ok], dirs[ok]
        w = np.stack([1 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], 1)
        n = np.einsum("ij,ijk->ik", w, VN[F[prim]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        cos = -np.einsum("ij,ij->i", n, d)
        front = cos > 0.2  # a real scanner loses grazing and back-facing surface
        t, prim, d, n = t[front], prim[front], d[front], n[front]
        seen[prim] = True
        P = cams[k] + (t + rng.normal(0, noise, len(t)))[:, None] * d
        n_out = int(outliers * len(P))
        if n_out:
            lo, hi = P.min(0) - 10, P.max(0) + 10
            P = np.concatenate([P, rng.uniform(lo, hi, (n_out, 3))])
            n = np.concatenate([n, rng.normal(size=(n_out, 3))])
            n /= np.linalg.norm(n, axis=1, keepdims=True)
        C = None
        if colours:
            C = 0.5 + 0.4 * np.stack([np.sin(P[:, 0] / 4), np.sin(P[:, 1] / 5), np.cos(P[:, 2] / 3)], 1)
        # the scanner's belief: rotated by this view's turntable angle error
        Rerr = rot_z(errors[k])
        out.append({"points": P @ Rerr.T, "normals": n @ Rerr.T, "colors": C,
                    "camera": Rerr @ cams[k], "angle": angles[k] + errors[k], "angle_error": errors[k]})
    return out, seen


def gauge(views):
    """The turn about z (3 x 3) that registration leaves: the mean of the views' angle errors.

    A stored view is ``Rz(e_k) p``; the prior edges pull each correction ``Rz(c - e_k)`` toward the
    identity, so ``c`` is the mean error and the merged points are ``Rz(c) p``.
    """
    return rot_z(float(np.mean([v["angle_error"] for v in views])))


def in_gauge(mesh, views):
    """The true mesh turned by :func:`gauge`: what a perfect merge of ``views`` returns."""
    V, F = mesh
    return V @ gauge(views).T, F


def _write_views(job_dir, views, pose):
    """``JOB/views/NN/cloud.ply`` and ``pose.json`` (``pose(k, view)``) for every view."""
    from geometry.open3d_cloud import write_cloud
    job_dir = Path(job_dir)
    for k, view in enumerate(views):
        d = job_dir / "views" / f"{k:02d}"
        d.mkdir(parents=True, exist_ok=True)
        write_cloud(d / "cloud.ply", view["points"], view["normals"], view["colors"])
        (d / "pose.json").write_text(json.dumps(pose(k, view)))
    return job_dir


def write_job(job_dir, views):
    """Write views as ``JOB/views/NN/cloud.ply`` and ``pose.json``, the scanner's layout."""
    # the keys rig.scanning writes (the points are already in the turntable/object frame)
    return _write_views(job_dir, views, lambda k, view: {
        "view": k, "angle_rad": float(view["angle"]), "angle_deg": float(np.degrees(view["angle"])),
        "camera_center_obj": [float(x) for x in view["camera"]]})


def rigid(R, t):
    """The 4 x 4 transform ``x -> R x + t``."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def moved_view(view, T):
    """A view (points, normals, camera) expressed in another frame: ``x -> T x``."""
    R, t = T[:3, :3], T[:3, 3]
    return dict(view, points=view["points"] @ R.T + t, normals=view["normals"] @ R.T, camera=R @ view["camera"] + t)


def random_frame(rng, *, degrees=(30.0, 120.0), shift=50.0):
    """A random rigid transform: a turn of ``degrees`` (uniform in the range) about a random axis
    and a shift of up to ``shift`` mm along each axis."""
    from scipy.spatial.transform import Rotation

    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R = Rotation.from_rotvec(np.radians(rng.uniform(*degrees)) * axis).as_matrix()
    return rigid(R, rng.uniform(-shift, shift, 3))


def camera_frame(camera, target):
    """The transform from the object's frame to a camera's own frame (origin at its centre, z along
    the view to ``target``, x to the right, y down: the frame ``rig scan`` writes single views in)."""
    forward = np.asarray(target, np.float64) - camera
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    R = np.stack([right, np.cross(forward, right), forward])
    return rigid(R, -R @ camera)


def write_camera_job(job_dir, views):
    """Write views already in their camera frames the way ``rig scan`` does without a turntable:
    ``views/NN/cloud.ply``, ``pose.json`` with ``"frame": "camera"``, ``"turntable": false``,
    identity ``R_obj_from_cam`` / zero ``t_obj_from_cam`` and the camera centre at the origin, and
    ``scan.json`` with ``"frame": "camera"``."""
    job_dir = _write_views(job_dir, views, lambda k, view: {
        "view": k, "frame": "camera", "turntable": False, "R_obj_from_cam": np.eye(3).tolist(),
        "t_obj_from_cam": [0.0, 0.0, 0.0], "camera_center_obj": [0.0, 0.0, 0.0]})
    (job_dir / "scan.json").write_text(json.dumps({"frame": "camera", "views": len(views)}))
    return job_dir


# --- measuring against the truth --------------------------------------------------------------

def surface_samples(V, F, per_face=3, rng=None):
    """Points on the triangles: centroids plus ``per_face - 1`` random points per face."""
    rng = np.random.default_rng(0) if rng is None else rng
    T = V[F]
    pts = [T.mean(1)]
    for _ in range(per_face - 1):
        a, b = rng.random((2, len(F), 1))
        flip = a + b > 1
        a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
        pts.append(T[:, 0] + a * (T[:, 1] - T[:, 0]) + b * (T[:, 2] - T[:, 0]))
    return np.concatenate(pts)


def distances_to(V, F, Q):
    """Unsigned distance from each point of Q to the mesh (V, F)."""
    return distance_to_mesh(V, F, Q)


def face_areas(V, F):
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)


def coverage(V_true, F_true, seen, V, F, *, tol=0.5):
    """Share of the seen true area (by area) whose points lie within ``tol`` mm of (V, F)."""
    Fs = F_true[seen]
    samples = surface_samples(V_true, Fs, per_face=3)
    near = (distances_to(V, F, samples) <= tol).reshape(3, -1).mean(0)
    area = face_areas(V_true, Fs)
    return float((near * area).sum() / area.sum())
