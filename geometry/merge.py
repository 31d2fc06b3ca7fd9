"""From the views' point clouds to one clean triangle mesh: filter, register, reconstruct, remesh.

Each stage is its own module (``cloud_filter``, ``registration``, ``reconstruct``, ``meshlab``);
this one chains them, chooses the scales they share (one voxel for filtering, registration and the
Poisson octree; one edge length for remeshing), checks the result is a surface the conformal core
can map, and reports what every stage did.
"""
from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from . import meshlab
from . import open3d_cloud as o3c
from .cloud_filter import default_voxel, filter_view
from .errors import InputError
from .mesh_quality import triangle_quality
from .reconstruct import fair_unseen, poisson_depth, poisson_surface, trim_surface
from .registration import register_views, register_views_free
from .topology import boundary_loops, check_mesh, mesh_topology, orient_faces

__all__ = ["merge_views", "DEFAULT_TARGET_VERTICES"]

DEFAULT_TARGET_VERTICES = 30000
#: closed=None closes the surface when trimming would drop more than this share of it in pieces.
SPLIT_SHARE = 0.02


def _view_name(cloud, i):
    return cloud.get("name") or f"view {i:02d}"


def _transform_points(T, P):
    return P @ T[:3, :3].T + T[:3, 3]


REGISTRATIONS = ("turntable", "free")


def merge_views(clouds, poses=None, *, target_vertices=None, edge=None, closed=None, progress=None,
                voxel=None, depth=None, max_angle_deg=8.0, min_overlap=None, colored=False, registration=None,
                seed=0):
    """Merge point clouds of several views into one remeshed triangle mesh.

    Parameters
    ----------
    clouds : list of dict
        One per view: ``"points"`` (n, 3) float in mm, optional ``"normals"`` (n, 3), ``"colors"``
        (n, 3) in [0, 1] and ``"name"`` (how errors name the view).
    poses : list of dict or None, optional
        One per view: ``"transform"`` (4, 4) mapping the cloud's frame to the common (turntable)
        frame, the registration's starting point (default identity: the clouds are already in one
        frame, as the scanner writes them); ``"camera"`` (3,) the camera position in the cloud's
        frame, toward which the normals are turned (default: the cloud's own normals decide);
        ``"frame"``: ``"camera"`` when the cloud is in its own camera's frame with no turntable
        pose (a single view, a rig without a turntable); ``"turntable"``: True when the pose is a
        calibrated turntable's (``rig scan`` on a rig that knows its turntable axis). When every
        pose is, views that overlap too little to be refined by ICP are merged on their poses
        as they are, with a warning, instead of being refused.
    target_vertices : int, optional
        Vertex count of the result (default 30,000 when ``edge`` is not given either).
    edge : float, optional
        Target edge length (mm) instead.
    closed : bool or None
        True: a closed surface (Poisson's, untrimmed; every hole closed), faired where no sample
        supports it (:func:`geometry.reconstruct.fair_unseen`). False: open where the views saw
        nothing (density trimmed), only small holes closed. None: trimmed, unless trimming splits
        the seen surface into pieces or leaves a surface with handles (genus 1 or more) and holes,
        which the conformal map takes only closed: then closed as with True. Holes that remain
        are closed if small. A single view is left open under None: closing it would invent its
        far side.
    progress : callable, optional
        ``progress(fraction, message)``.
    voxel : float, optional
        Voxel edge (mm) for filtering, registration and merging; default from the point density
        (about 80,000 points per view), at most half the target edge.
    depth : int, optional
        Poisson octree depth; default from the voxel and the target edge (finest cells the larger
        of 1.25 voxels and 0.4 edges), at most 9.
    max_angle_deg, colored :
        Passed to :func:`geometry.registration.register_views` (turntable registration).
    min_overlap : float, optional
        Least overlap of a registered pair; default 0.1 with a turntable prior, 0.15 without
        (:func:`geometry.registration.register_views_free`).
    registration : {"turntable", "free"} or None
        "turntable": ICP from the poses as priors. "free": registration alone, from the geometry
        (FPFH + RANSAC, then ICP and a pose graph), for clouds each in its own camera frame; the
        poses' transforms are not used and the result is in the first cloud's frame. None (the
        default): "free" when every pose says ``"frame": "camera"``, else "turntable".
    seed : int
        Seed of the free registration's RANSAC (the same views give the same mesh on every run).

    Returns
    -------
    V : (n, 3) float64
        Vertices in the common frame (mm): the turntable's, or with free registration the first
        cloud's.
    F : (m, 3) int64
        Triangles, counter-clockwise seen from outside.
    report : dict
        ``views`` (per view point counts), ``registration`` (with ``method``: "turntable", "free"
        or "none" for one view), ``frame`` (the frame of V), ``reconstruction``, ``remesh``,
        ``topology`` (vertices, faces, components, boundaries, euler, genus), ``quality`` (see
        :func:`geometry.mesh_quality.triangle_quality`), ``self_intersecting_faces``, ``closed``,
        ``voxel_mm``, ``edge_mm``, ``timings_s``, ``warnings`` (list of str: a merge on the
        turntable's poses where the views overlap too little to refine them).

    Raises
    ------
    InputError
        No clouds, an empty cloud, views that do not overlap enough to register (naming the
        pair; views on calibrated turntable poses are merged on them instead), or a
        reconstruction that fails.
    """
    say = progress or (lambda fraction, message: None)
    closed_asked = closed
    timings = {}
    clock = time.perf_counter()
    if edge is not None and target_vertices is not None:
        raise InputError("give either a target vertex count or an edge length, not both")
    if edge is not None and not edge > 0:
        raise InputError(f"the edge length must be positive, not {edge}")
    if target_vertices is not None and int(target_vertices) < 100:
        raise InputError(f"a target of {target_vertices} vertices is too few for a scan mesh",
                         hint="ask for at least 100 vertices")
    if edge is None and target_vertices is None:
        target_vertices = DEFAULT_TARGET_VERTICES
    clouds = list(clouds)
    if not clouds:
        raise InputError("no point clouds to merge", hint="scan the object first (rig scan)")
    poses = [{} for _ in clouds] if poses is None else list(poses)
    if len(poses) != len(clouds):
        raise InputError(f"{len(clouds)} clouds but {len(poses)} poses", hint="give one pose per cloud")
    for i, cloud in enumerate(clouds):
        P = np.asarray(cloud.get("points", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
        if not np.isfinite(P).all(1).any():
            raise InputError(f"{_view_name(cloud, i)} holds no points",
                             hint="re-scan this view or leave it out")
    registration = _registration_kind(registration, poses, clouds)
    if min_overlap is None:
        min_overlap = 0.15 if registration == "free" else 0.1
    if len(clouds) == 1 and closed is None:
        closed = False  # one view saw one side: closing it would invent the other
    priors = np.stack([np.asarray(p.get("transform", np.eye(4)), dtype=np.float64) for p in poses])

    # 1. filter each view
    if voxel is None:
        voxel = max(default_voxel(_finite(c["points"]), target_points=80000) for c in clouds)
        if edge is not None:
            voxel = min(voxel, edge / 2.0)
    voxel = float(voxel)
    views, view_report = [], []
    for i, (cloud, pose) in enumerate(zip(clouds, poses)):
        say(0.05 + 0.15 * i / len(clouds), f"filtering {_view_name(cloud, i)}")
        view = filter_view(cloud, voxel=voxel, camera=pose.get("camera"), name=_view_name(cloud, i))
        views.append(view)
        view_report.append({"view": i, "name": _view_name(cloud, i), **view["stats"]})
    timings["filter"] = time.perf_counter() - clock

    # 2. register
    clock = time.perf_counter()
    say(0.2, "registering the views")
    names = [_view_name(c, i) for i, c in enumerate(clouds)]
    if registration == "free":
        final, registration_report = register_views_free(views, voxel=voxel, min_overlap=min_overlap, seed=seed,
                                                         names=names)
    else:
        calibrated = all(p.get("turntable") is True for p in poses)
        final, registration_report = register_views(views, priors, voxel=voxel, max_angle_deg=max_angle_deg,
                                                    min_overlap=min_overlap, colored=colored, names=names,
                                                    calibrated=calibrated)
        registration_report = {"method": "turntable", **registration_report}
    if len(views) == 1:
        registration_report["method"] = "none"  # one view: nothing to register it to
    frame = f"the camera frame of {names[0]}" if registration == "free" else "the turntable (object) frame"
    timings["register"] = time.perf_counter() - clock

    # 3. merge and reconstruct
    clock = time.perf_counter()
    say(0.45, "reconstructing the surface")
    P = np.concatenate([_transform_points(T, v["points"]) for T, v in zip(final, views)])
    N = np.concatenate([v["normals"] @ T[:3, :3].T for T, v in zip(final, views)])
    P, N, _ = o3c.voxel_downsample(P, N, voxel=voxel)
    keep = np.linalg.norm(N, axis=1) > 0.5  # opposite normals in one voxel cancel: no orientation there
    P, N = P[keep], N[keep]
    if depth is None:
        # Octree cells need not be finer than the samples (1.25 voxels) nor than a fraction of the
        # target edge: a finer octree only costs time in Poisson and in the decimation after it.
        edge_estimate = edge if edge is not None else meshlab.edge_for_vertices(
            _area_estimate(P, 4.0 * voxel), target_vertices)
        depth = poisson_depth(P, max(1.25 * voxel, edge_estimate / 2.5), highest=9)
    V0, F0, density = poisson_surface(P, N, depth=depth)
    reconstruction = {"depth": int(depth), "poisson_vertices": int(len(V0)), "poisson_faces": int(len(F0))}
    V, F, trimmed = trim_surface(V0, F0, density, P, trim=closed is not True, max_distance=3.0 * voxel)
    if closed is None and trimmed["removed_share"] > SPLIT_SHARE:
        # Trimming split what the views saw into pieces (a ring seen from above loses the patch of
        # its underside seen through the hole): an open mesh would drop seen surface and change
        # the genus, so close it instead.
        split = trimmed
        V, F, trimmed = trim_surface(V0, F0, density, P, trim=False)
        trimmed["closed_because_trimming_split"] = split
        closed = True
    elif closed is None:
        holed = _holed_handles(V, F)
        if holed is not None:
            # A surface with handles and a hole (a ring whose underside no view saw) cannot be mapped
            # with its hole: the conformal stage closes it, with a flat fan across the whole unseen
            # region, which changes the surface's conformal shape (the scanned ring's lattice went
            # from tau = 2.04i to 1.04i). Closed here, Poisson's surface faired where unseen (below)
            # keeps it (2.02i).
            V, F, trimmed = trim_surface(V0, F0, density, P, trim=False)
            trimmed["closed_because_holes_in_genus"] = holed
            closed = True
    reconstruction.update(trimmed)
    timings["reconstruct"] = time.perf_counter() - clock

    # 4. remesh and repair
    clock = time.perf_counter()
    say(0.7, "remeshing")
    diagonal = float(np.linalg.norm(np.ptp(P, axis=0)))
    if edge is None:
        edge_guess = meshlab.edge_for_vertices(meshlab.surface_area(V, F), target_vertices)
    else:
        edge_guess = float(edge)
    if closed is True:
        max_hole_edges = 1_000_000  # every hole (pymeshlab takes a C int)
    else:
        max_hole_edges = max(12, int(0.05 * diagonal / edge_guess))
    V, F, remesh_report = meshlab.remesh(V, F, edge=edge, target_vertices=target_vertices,
                                         max_hole_edges=max_hole_edges)
    remesh_report["max_hole_edges"] = None if closed is True else int(max_hole_edges)
    timings["remesh"] = time.perf_counter() - clock
    if closed is True and len(F):
        # Poisson's closed surface is a guess where no view looked (4 to 10 mm off under the
        # simulated ring): the smoothest continuation of the seen surface is a better one.
        clock = time.perf_counter()
        say(0.85, "fairing the unseen surface")
        V, reconstruction["fair_unseen"] = fair_unseen(V, F, P, max_distance=3.0 * voxel)
        timings["fair"] = time.perf_counter() - clock

    # 5. check and report
    clock = time.perf_counter()
    say(0.9, "checking the mesh")
    if len(F) == 0:
        raise InputError("surface reconstruction failed: nothing is left after remeshing",
                         hint="the views are too sparse or too noisy; re-scan")
    F = _orient_outward(V, F, P, N)
    try:
        check_mesh(V, F)
    except InputError as exc:
        raise InputError(f"surface reconstruction failed: the remeshed surface is not a clean "
                         f"manifold ({exc.message})", hint="re-scan, or try a larger edge length") from None
    topology = mesh_topology(V, F)
    report = {
        "views": view_report,
        "registration": registration_report,
        "frame": frame,
        "reconstruction": reconstruction,
        "remesh": remesh_report,
        "topology": {k: topology[k] for k in ("vertices", "faces", "components", "boundaries", "euler",
                                              "genus")},
        "quality": triangle_quality(V, F),
        "self_intersecting_faces": meshlab.self_intersections(V, F),
        "closed": topology["boundaries"] == 0,
        "mode": {True: "closed", False: "open", None: "auto"}[closed_asked],
        "boundary_lengths": [int(len(loop)) for loop in boundary_loops(F)],
        "voxel_mm": voxel,
        "edge_mm": float(remesh_report["edge_mm"]),
        "points_merged": int(len(P)),
        "warnings": list(registration_report.get("warnings", [])),
    }
    timings["check"] = time.perf_counter() - clock
    report["timings_s"] = {k: round(v, 3) for k, v in timings.items()}
    report["timings_s"]["total"] = round(sum(timings.values()), 3)
    say(1.0, "mesh done")
    return V, F, report


def _holed_handles(V, F):
    """The trimmed surface's genus and boundary count if it has both handles and holes, else None."""
    topology = mesh_topology(V, F)
    if topology["genus"] >= 1 and topology["boundaries"] >= 1:
        return {"genus": int(topology["genus"]), "boundaries": int(topology["boundaries"])}
    return None


def _registration_kind(asked, poses, clouds):
    """"turntable" or "free" from the argument, or from the poses' frames when not asked."""
    if asked is not None:
        if asked not in REGISTRATIONS:
            raise InputError(f"unknown registration {asked!r}", hint=f"use one of {', '.join(REGISTRATIONS)}")
        return asked
    camera = [p.get("frame") == "camera" for p in poses]
    if all(camera):
        return "free"
    if any(camera):
        # a turntable view's cloud and a camera-frame cloud have no frame in common to start from
        mixed = ", ".join(_view_name(c, i) for i, (c, cam) in enumerate(zip(clouds, camera)) if cam)
        raise InputError(f"some views are in their camera's frame ({mixed}) and the others in the "
                         "turntable's", hint="merge views of one scan at a time")
    return "turntable"


def _area_estimate(P, cell):
    """Surface area (mm^2) of a cloud from the cubes of edge ``cell`` it occupies.

    A surface crosses on average 1.5 cubes per ``cell^2`` of its area (the mean of
    ``|nx| + |ny| + |nz|`` over directions), whatever the sampling density, and overlapping views
    do not count twice.
    """
    occupied = len(np.unique(np.floor(P / cell).astype(np.int64), axis=0))
    return float(occupied * cell ** 2 / 1.5)


def _finite(P):
    P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    return P[np.isfinite(P).all(1)]


def _orient_outward(V, F, P, N):
    """Orient the faces consistently, then flip all if they disagree with the cloud's normals."""
    F, _ = orient_faces(F)
    C = V[F].mean(1)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    _, nearest = cKDTree(P).query(C, k=1)
    agree = np.einsum("ij,ij->i", n, N[nearest])
    if np.sum(np.sign(agree)) < 0:
        return F[:, [0, 2, 1]].copy()
    return F
