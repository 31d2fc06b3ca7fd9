"""The mesh stage: a job's views merged into ``mesh.ply`` and ``mesh.json``.

Reads ``JOB/views/NN/cloud.ply`` (points in mm in the turntable/object frame, as ``rig scan``
writes them) with ``JOB/views/NN/pose.json`` (the camera centre in that frame, toward which the
normals are turned), runs :func:`geometry.merge.merge_views`, and writes the mesh and its report.

Views scanned without a turntable (one view, or a rig whose calibration has no turntable axis)
are each in their own camera's frame: their pose.json says ``"frame": "camera"`` and
``"turntable": false`` (``R_obj_from_cam`` the identity, ``t_obj_from_cam`` and
``camera_center_obj`` zero), or scan.json says ``"frame": "camera"``. They are merged by
registration alone (FPFH + RANSAC, ICP, a pose graph: no turntable prior), and the mesh is in the
first view's camera frame; a single view is meshed alone, as an open surface.
Nothing is written unless the whole merge succeeds, and the views are only read, so a failure
leaves the job as it was.

Also :func:`mesh_clouds` for point clouds from elsewhere (another scanner, a photogrammetry tool),
optionally with a poses file.

``mesh.json`` (schema ``leafweave.mesh/1``): ``inputs``, ``parameters``, ``topology`` (vertices,
faces, components, boundaries, euler, genus: as ``rig foliate`` reports it), ``quality``
(min_angle_deg, max_angle_deg, share_angle_below_20, share_all_angles_25, share_obtuse,
share_negative_cotan, mean_edge_mm), ``registration`` (``method``: "turntable", "free" or
"none" for a single view; with a turntable, per pair: source, target, loop_closure, overlap,
fitness, rmse_mm, final_fitness, final_rmse_mm, correction_deg, correction_mm, method, status;
per view: corrections angle_deg, about_z_deg, shift_mm; rmse_mm; free: see
:func:`geometry.registration.register_views_free`, per pair the coarse figures (feature matches,
RANSAC candidates with inliers, fitness, rmse_mm) and the fine ones), ``reconstruction``
(Poisson depth, what trimming removed, ``closed_because_trimming_split`` or
``closed_because_holes_in_genus`` when the mode by default closed the surface, and
``fair_unseen``: how many vertices no view supported were faired), ``remesh``, ``views`` (point counts per filter step),
``self_intersecting_faces``, ``closed``, ``mode``, ``boundary_lengths``, ``voxel_mm``, ``edge_mm``,
``frame`` (the mesh's: the turntable's, or the first view's camera frame),
``points_merged``, ``timings_s`` (read, filter, register, reconstruct, remesh, fair when closed,
check, total) and ``warnings``.

Views whose pose.json says ``"turntable": true`` (``rig scan`` on a rig whose calibration knows the
turntable axis) are on the calibrated turntable's poses: where they overlap too little for ICP to
refine them, they are merged on those poses as they are, and a warning says so with the overlaps
(in the log, ``warnings`` of mesh.json and so of the job's mesh record; ``registration.unrefined``
names the groups of views left on the poses). Any other views that do not overlap are refused.
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from geometry.errors import InputError
from geometry.files import atomic_write_json
from geometry.mesh_io import write_ply

__all__ = ["mesh_job", "mesh_clouds", "read_view", "read_poses"]

log = logging.getLogger(__name__)

#: Keys of pose.json that may hold the camera centre in the cloud's frame, most specific first.
CAMERA_KEYS = ("camera_center_obj", "camera_position_mm", "camera")
#: Keys of pose.json that may hold a cloud-to-turntable transform (4 x 4), if the cloud is not
#: already in the turntable frame.
TRANSFORM_KEYS = ("T_turntable_from_cloud", "transform")


def _read_json(path):
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputError("file not found", path=path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid JSON ({exc})", path=path, hint="re-create the file") from None


def _pose_from(entry, path):
    """A merge pose dict (``transform``, ``camera``) from one pose.json object."""
    if not isinstance(entry, dict):
        raise InputError("a pose must be a JSON object", path=path)
    pose = {}
    if entry.get("frame") == "camera" or entry.get("turntable") is False:
        _check_camera_frame(entry, path)
        pose["frame"] = "camera"
    elif entry.get("turntable") is True:
        # rig scan on a rig whose calibration knows the turntable axis: the pose is the
        # calibrated turntable's, good without any overlap (merge_views falls back on it)
        pose["turntable"] = True
    for key in TRANSFORM_KEYS:
        if key in entry:
            T = np.asarray(entry[key], dtype=np.float64)
            if T.shape != (4, 4) or not np.isfinite(T).all() or abs(np.linalg.det(T[:3, :3]) - 1) > 1e-3:
                raise InputError(f"{key!r} must be a 4 x 4 rigid transform", path=path)
            pose["transform"] = T
            break
    for key in CAMERA_KEYS:
        if key in entry:
            c = np.asarray(entry[key], dtype=np.float64).reshape(-1)
            if c.shape != (3,) or not np.isfinite(c).all():
                raise InputError(f"{key!r} must be three numbers (mm)", path=path)
            pose["camera"] = c
            break
    return pose


def _check_camera_frame(entry, path):
    """A camera-frame pose (``"frame": "camera"``, ``"turntable": false``) as ``rig scan`` writes
    it for a single view or a rig without a turntable: the cloud is in its camera's frame, so
    ``R_obj_from_cam`` is the identity, ``t_obj_from_cam`` zero, and no transform is given; the
    views are then merged by registration alone. Anything else contradicts itself."""
    if entry.get("frame") not in (None, "camera") or entry.get("turntable") not in (None, False):
        raise InputError(f"pose.json says both frame {entry.get('frame')!r} and turntable "
                         f"{entry.get('turntable')!r}", path=path,
                         hint='a camera-frame view has "frame": "camera" and "turntable": false')
    for key, identity in (("R_obj_from_cam", np.eye(3)), ("t_obj_from_cam", np.zeros(3))):
        if key in entry:
            value = np.asarray(entry[key], dtype=np.float64)
            if value.shape != identity.shape or not np.allclose(value, identity, atol=1e-9):
                raise InputError(f"{key!r} must be the identity for a cloud in the camera frame", path=path,
                                 hint="re-scan, or remove \"frame\": \"camera\" if the cloud is in the "
                                      "turntable frame")
    given = [key for key in TRANSFORM_KEYS if key in entry]
    if given:
        raise InputError(f"a cloud in the camera frame has no turntable transform, but {given[0]!r} is given",
                         path=path, hint="re-scan, or give poses for a turntable scan")


def read_view(cloud_path):
    """Read one cloud (and the pose.json beside it, if any) as merge inputs.

    Returns
    -------
    cloud : dict
        ``points``, ``normals``, ``colors``, ``name``.
    pose : dict
        ``camera`` and/or ``transform`` where pose.json gives them.
    """
    from geometry.open3d_cloud import read_cloud

    cloud_path = Path(cloud_path)
    cloud = read_cloud(cloud_path)
    cloud["name"] = str(cloud_path)
    pose_path = cloud_path.parent / "pose.json"
    pose = _pose_from(_read_json(pose_path), pose_path) if pose_path.is_file() else {}
    return cloud, pose


def read_poses(path, count):
    """Read a poses file for ``--clouds``: a JSON list (or ``{"poses": [...]}``) of pose objects.

    Each pose has ``transform`` (4 x 4, cloud frame to the common frame) and/or ``camera`` (the
    camera centre in the cloud's frame); a bare 4 x 4 list is a transform.
    """
    data = _read_json(path)
    if isinstance(data, dict) and "poses" in data:
        data = data["poses"]
    if not isinstance(data, list):
        raise InputError("a poses file holds a list of poses, one per cloud", path=path)
    if len(data) != count:
        raise InputError(f"{len(data)} poses for {count} clouds", path=path, hint="give one pose per cloud")
    poses = []
    for entry in data:
        if isinstance(entry, list):
            entry = {"transform": entry}
        poses.append(_pose_from(entry, path))
    return poses


def _scan_frame(path):
    """``scan.json``'s ``"frame"`` when it is a string (None without the file or the key)."""
    if not Path(path).is_file():
        return None
    data = _read_json(path)
    frame = data.get("frame") if isinstance(data, dict) else None
    return frame if isinstance(frame, str) else None


def _write_outputs(mesh_path, json_path, V, F, summary):
    write_ply(mesh_path, V, F)
    atomic_write_json(json_path, summary)


def _summary(report, inputs, params, read_s):
    for warning in report.get("warnings", []):
        log.warning(warning)
    report = dict(report)
    report["timings_s"] = dict(report["timings_s"], read=round(read_s, 3))
    report["timings_s"]["total"] = round(report["timings_s"]["total"] + read_s, 3)
    return {"schema": "leafweave.mesh/1", "inputs": inputs, "parameters": params, **report}


def mesh_job(job_dir, *, target_vertices=None, edge=None, closed=None, progress=None):
    """Merge a job's views into ``JOB/mesh.ply`` and ``JOB/mesh.json``.

    Parameters
    ----------
    job_dir : str or os.PathLike
        The job folder, with ``views/NN/cloud.ply`` (and ``pose.json``).
    target_vertices : int, optional
        Vertices of the mesh (default 30,000 unless ``edge`` is given).
    edge : float, optional
        Target edge length (mm) instead.
    closed : bool or None
        True closes the surface, False leaves unseen regions open, None decides by hole size.
    progress : callable, optional
        ``progress(fraction, message)``.

    Returns
    -------
    summary : dict
        What ``mesh.json`` holds: ``topology`` (vertices, faces, components, boundaries, euler,
        genus), ``quality``, ``registration``, ``reconstruction``, ``remesh``, ``timings_s`` and
        the inputs; plus ``mesh`` (the path written).

    Raises
    ------
    InputError
        No views, an unreadable or empty cloud, views that do not overlap, a failed reconstruction.
    """
    from geometry.merge import merge_views

    job_dir = Path(job_dir)
    views_dir = job_dir / "views"
    t0 = time.perf_counter()
    paths = sorted(views_dir.glob("*/cloud.ply"))
    if not paths:
        raise InputError("no views to merge (no views/*/cloud.ply)", path=job_dir,
                         hint="scan the object first: rig scan ... --out JOB")
    scan_frame = _scan_frame(job_dir / "scan.json")
    clouds, poses = [], []
    for k, path in enumerate(paths):
        if progress:
            progress(0.05 * k / len(paths), f"reading {path.parent.name}/cloud.ply")
        cloud, pose = read_view(path)
        cloud["name"] = f"view {path.parent.name}"
        if scan_frame == "camera":
            # scan.json speaks for every view (a view whose pose.json is missing too)
            if "transform" in pose:
                raise InputError("scan.json says the views are in their camera frames, but this view's "
                                 "pose.json gives a turntable transform", path=path.parent / "pose.json",
                                 hint="re-scan the job")
            pose["frame"] = "camera"
        clouds.append(cloud)
        poses.append(pose)
    read_s = time.perf_counter() - t0
    params = {"target_vertices": target_vertices, "edge_mm": edge, "closed": closed}
    try:
        V, F, report = merge_views(clouds, poses, target_vertices=target_vertices, edge=edge, closed=closed,
                                   progress=progress)
    except InputError as exc:
        raise InputError(exc.message, path=exc.path or views_dir, hint=exc.hint) from None
    inputs = {"views": [str(p.relative_to(job_dir)) for p in paths]}
    summary = _summary(report, inputs, params, read_s)
    _write_outputs(job_dir / "mesh.ply", job_dir / "mesh.json", V, F, summary)
    return dict(summary, mesh=str(job_dir / "mesh.ply"))


def mesh_clouds(cloud_paths, out_path, *, poses_path=None, target_vertices=None, edge=None, closed=None,
                progress=None):
    """Merge point clouds from anywhere into ``out_path`` (a PLY) and ``out_path`` with ``.json``.

    Without ``poses_path`` the clouds must already be roughly in one frame (within a few degrees
    and millimetres); a ``pose.json`` beside a cloud is used for its camera centre.
    """
    from geometry.merge import merge_views

    t0 = time.perf_counter()
    cloud_paths = [Path(p) for p in cloud_paths]
    if not cloud_paths:
        raise InputError("no point clouds given", hint="rig mesh --clouds a.ply b.ply ... --out mesh.ply")
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".ply":
        raise InputError("the output mesh must be a .ply file", path=out_path)
    clouds, poses = [], []
    for path in cloud_paths:
        cloud, pose = read_view(path)
        clouds.append(cloud)
        poses.append(pose)
    if poses_path is not None:
        given = read_poses(poses_path, len(cloud_paths))
        poses = [dict(p, **g) for p, g in zip(poses, given)]
    read_s = time.perf_counter() - t0
    params = {"target_vertices": target_vertices, "edge_mm": edge, "closed": closed}
    V, F, report = merge_views(clouds, poses, target_vertices=target_vertices, edge=edge, closed=closed,
                               progress=progress)
    inputs = {"clouds": [str(p) for p in cloud_paths], "poses": None if poses_path is None else str(poses_path)}
    summary = _summary(report, inputs, params, read_s)
    _write_outputs(out_path, out_path.with_suffix(".json"), V, F, summary)
    return dict(summary, mesh=str(out_path))
