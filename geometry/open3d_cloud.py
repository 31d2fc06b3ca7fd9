"""The one module that imports Open3D for point clouds, registration and Poisson reconstruction.

Every function takes and returns numpy arrays, so the rest of ``geometry`` never sees an Open3D
object and a change of Open3D's API (it changes between minor versions: pinned to 0.20) is fixed
here alone. Ray casting is ``geometry/raycast.py``'s business, not this module's.

Conventions: points ``P : (n, 3) float64`` in millimetres, normals ``N : (n, 3) float64`` of unit
length, colours ``C : (n, 3) float64`` in [0, 1]; a rigid transform ``T : (4, 4) float64`` maps
column vectors, ``p_target = T @ p_source``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import InputError

try:  # Open3D needs the Debian package libusb-1.0-0 to import (see the shared notes)
    import open3d as o3d
except ImportError as exc:  # pragma: no cover - depends on the machine
    raise ImportError("open3d failed to import; on Debian install libusb-1.0-0 "
                      f"(apt-get install libusb-1.0-0): {exc}") from exc

__all__ = [
    "read_cloud", "write_cloud", "voxel_downsample", "statistical_inliers", "radius_inliers",
    "estimate_normals", "nearest_distances", "icp", "information_matrix", "optimize_pose_graph",
    "poisson", "evaluate", "fpfh_features",
]

_reg = o3d.pipelines.registration
o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)


def _pcd(P, N=None, C=None):
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(P, np.float64)))
    if N is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(N, np.float64))
    if C is not None:
        pcd.colors = o3d.utility.Vector3dVector(np.ascontiguousarray(C, np.float64))
    return pcd


def read_cloud(path):
    """Read a point cloud (PLY, PCD, XYZ, PTS) with its normals and colours if it has them.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    cloud : dict
        ``"points"`` (n, 3) float64, ``"normals"`` (n, 3) float64 or None, ``"colors"`` (n, 3)
        float64 in [0, 1] or None.

    Raises
    ------
    InputError
        If the file is missing or Open3D cannot read it.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("point cloud file not found", path=path)
    pcd = o3d.io.read_point_cloud(str(path))
    P = np.asarray(pcd.points, dtype=np.float64)
    if len(P) == 0 and path.stat().st_size > 0:
        # Open3D reports unreadable files only on its log; an empty result from a non-empty file
        # may still be a valid header with no vertices, which the caller reports as empty.
        with open(path, "rb") as fh:
            head = fh.read(3)
        if path.suffix.lower() == ".ply" and head != b"ply":
            raise InputError("not a PLY file", path=path, hint="export the cloud as PLY")
    N = np.asarray(pcd.normals, dtype=np.float64) if pcd.has_normals() else None
    C = np.asarray(pcd.colors, dtype=np.float64) if pcd.has_colors() else None
    return {"points": P.copy(), "normals": None if N is None else N.copy(),
            "colors": None if C is None else C.copy()}


def write_cloud(path, P, N=None, C=None):
    """Write a binary PLY point cloud (the caller makes it atomic).

    Parameters
    ----------
    path : str or os.PathLike
    P : (n, 3) float
    N : (n, 3) float, optional
    C : (n, 3) float in [0, 1], optional
    """
    if not o3d.io.write_point_cloud(str(path), _pcd(P, N, C), write_ascii=False):
        raise OSError(f"Open3D could not write {path}")


def voxel_downsample(P, N=None, C=None, *, voxel):
    """Average points, normals and colours per cubic voxel of edge ``voxel`` (mm).

    Returns
    -------
    P, N, C : arrays (normals renormalised) or None where the input had none.
    """
    down = _pcd(P, N, C).voxel_down_sample(float(voxel))
    P2 = np.asarray(down.points, dtype=np.float64).copy()
    N2 = None
    if N is not None:
        N2 = np.asarray(down.normals, dtype=np.float64).copy()
        length = np.linalg.norm(N2, axis=1, keepdims=True)
        N2 /= np.where(length > 0, length, 1.0)
    C2 = None if C is None else np.asarray(down.colors, dtype=np.float64).copy()
    return P2, N2, C2


def statistical_inliers(P, *, neighbours=20, std_ratio=2.0):
    """Indices of points whose mean distance to their neighbours is not unusually large.

    Returns
    -------
    keep : (k,) int64
    """
    if len(P) <= neighbours:
        return np.arange(len(P), dtype=np.int64)
    _, keep = _pcd(P).remove_statistical_outlier(int(neighbours), float(std_ratio))
    return np.asarray(keep, dtype=np.int64)


def radius_inliers(P, *, radius, min_points):
    """Indices of points with at least ``min_points`` others within ``radius`` (mm)."""
    if len(P) == 0:
        return np.zeros(0, dtype=np.int64)
    _, keep = _pcd(P).remove_radius_outlier(int(min_points), float(radius))
    return np.asarray(keep, dtype=np.int64)


def estimate_normals(P, *, radius, max_nn=30, toward=None):
    """Unit normals by local plane fits, flipped to face the point ``toward`` if given.

    Parameters
    ----------
    P : (n, 3) float
    radius : float
        Neighbourhood radius (mm); at most ``max_nn`` neighbours are used.
    toward : (3,) float, optional
        The camera position in the cloud's frame.

    Returns
    -------
    N : (n, 3) float64
    """
    pcd = _pcd(P)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=float(radius), max_nn=int(max_nn)))
    N = np.asarray(pcd.normals, dtype=np.float64).copy()
    if toward is not None:
        flip = np.einsum("ij,ij->i", N, np.asarray(toward, np.float64)[None, :] - P) < 0
        N[flip] *= -1
    return N


def nearest_distances(P, Q):
    """Distance from each point of ``P`` to its nearest point of ``Q``.

    Returns
    -------
    d : (len(P),) float64
    """
    if len(Q) == 0:
        return np.full(len(P), np.inf)
    return np.asarray(_pcd(P).compute_point_cloud_distance(_pcd(Q)), dtype=np.float64)


def icp(source, target, *, init, max_distance, method="symmetric", max_iteration=30, tukey=None):
    """Refine the transform that maps ``source`` onto ``target``.

    Parameters
    ----------
    source, target : dict
        ``"points"``, ``"normals"`` (required for symmetric and coloured ICP), ``"colors"``
        (required for coloured ICP).
    init : (4, 4) float
        Starting transform, source frame to target frame.
    max_distance : float
        Correspondences farther apart than this (mm) are ignored.
    method : {"symmetric", "generalized", "colored", "point_to_plane"}
        Symmetric point-to-plane and generalized ICP stay stable on near-symmetric objects where
        plain point-to-plane slides to wrong minima (shared notes); coloured ICP adds a photometric
        term where the clouds carry colour.
    max_iteration : int
    tukey : float, optional
        Scale (mm) of a Tukey robust kernel for the symmetric and generalized estimators, which
        lowers the pull of the ragged borders where two views stop overlapping.

    Returns
    -------
    T : (4, 4) float64
    fitness : float
        Share of source points with a correspondence within ``max_distance``.
    rmse : float
        RMS distance of those correspondences (mm).
    """
    src = _pcd(source["points"], source.get("normals"), source.get("colors") if method == "colored" else None)
    tgt = _pcd(target["points"], target.get("normals"), target.get("colors") if method == "colored" else None)
    criteria = _reg.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7,
                                           max_iteration=int(max_iteration))
    init = np.asarray(init, dtype=np.float64)
    d = float(max_distance)
    kernel = None if tukey is None else _reg.TukeyLoss(float(tukey))
    if method == "symmetric":
        estimation = _reg.TransformationEstimationSymmetric() if kernel is None else \
            _reg.TransformationEstimationSymmetric(kernel)
        result = _reg.registration_symmetric_icp(src, tgt, d, init, estimation, criteria)
    elif method == "generalized":
        estimation = _reg.TransformationEstimationForGeneralizedICP() if kernel is None else \
            _reg.TransformationEstimationForGeneralizedICP(kernel)
        result = _reg.registration_generalized_icp(src, tgt, d, init, estimation, criteria)
    elif method == "colored":
        result = _reg.registration_colored_icp(src, tgt, d, init, _reg.TransformationEstimationForColoredICP(),
                                               criteria)
    elif method == "point_to_plane":
        result = _reg.registration_icp(src, tgt, d, init, _reg.TransformationEstimationPointToPlane(), criteria)
    else:
        raise ValueError(f"unknown ICP method {method!r}")
    return np.asarray(result.transformation, dtype=np.float64).copy(), float(result.fitness), \
        float(result.inlier_rmse)


def information_matrix(source_points, target_points, *, transform, max_distance):
    """The 6 x 6 information matrix of a pairwise alignment (Open3D's point-to-point form)."""
    return np.asarray(_reg.get_information_matrix_from_point_clouds(
        _pcd(source_points), _pcd(target_points), float(max_distance), np.asarray(transform, np.float64)),
        dtype=np.float64).copy()


def optimize_pose_graph(poses, edges, *, max_distance, reference=0, edge_prune_threshold=0.25,
                        preference_loop_closure=1.0, max_iteration=200):
    """Optimise view poses over a pose graph with Open3D's Levenberg-Marquardt global optimisation.

    Parameters
    ----------
    poses : (k, 4, 4) float
        Initial poses, view frame to common frame.
    edges : list of dict
        Each with ``"source"``, ``"target"`` (view indices), ``"transform"`` (4, 4) mapping source
        points to the target's frame, ``"information"`` (6, 6) and ``"uncertain"`` (bool: loop
        closures are uncertain and may be pruned; odometry edges are not).
    max_distance : float
        The correspondence distance the information matrices were computed with (mm).
    reference : int
        The view whose pose stays fixed.

    Returns
    -------
    poses : (k, 4, 4) float64
        Optimised poses.
    pruned : list of int
        Indices into ``edges`` of the uncertain edges the optimiser rejected.
    """
    graph = _reg.PoseGraph()
    for T in np.asarray(poses, dtype=np.float64):
        graph.nodes.append(_reg.PoseGraphNode(T))
    for edge in edges:
        graph.edges.append(_reg.PoseGraphEdge(int(edge["source"]), int(edge["target"]),
                                              np.asarray(edge["transform"], np.float64),
                                              np.asarray(edge["information"], np.float64),
                                              uncertain=bool(edge["uncertain"])))
    option = _reg.GlobalOptimizationOption(max_correspondence_distance=float(max_distance),
                                           edge_prune_threshold=float(edge_prune_threshold),
                                           preference_loop_closure=float(preference_loop_closure),
                                           reference_node=int(reference))
    criteria = _reg.GlobalOptimizationConvergenceCriteria()
    criteria.max_iteration = int(max_iteration)
    _reg.global_optimization(graph, _reg.GlobalOptimizationLevenbergMarquardt(), criteria, option)
    out = np.stack([np.asarray(node.pose, dtype=np.float64) for node in graph.nodes])
    # Pruning removes edges from the graph; find which ones are gone by their (source, target).
    kept = {(int(e.source_node_id), int(e.target_node_id)) for e in graph.edges}
    pruned = [i for i, e in enumerate(edges) if (int(e["source"]), int(e["target"])) not in kept]
    return out, pruned


def poisson(P, N, *, depth, scale=1.1, samples_per_node=1.5, point_weight=4.0, threads=1):
    """Screened Poisson surface reconstruction (Kazhdan and Hoppe 2013, Open3D's copy).

    Parameters
    ----------
    P : (n, 3) float
    N : (n, 3) float
        Oriented normals (outward).
    depth : int
        Octree depth; the finest cells are about ``scale * extent / 2**depth`` wide.
    threads : int
        1 (the default) gives the same surface on every run. More (-1: every core) is faster,
        but the solver's parallel sums then add up in a different order each time, and the
        surface differs from run to run by a few vertices.

    Returns
    -------
    V : (v, 3) float64
    F : (f, 3) int64
    density : (v,) float64
        Per-vertex sample density (log-like: the octree depth the vertex's support reached).
    """
    mesh, density = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        _pcd(P, N), depth=int(depth), scale=float(scale), linear_fit=False, n_threads=int(threads),
        samples_per_node=float(samples_per_node), point_weight=float(point_weight))
    V = np.asarray(mesh.vertices, dtype=np.float64).copy()
    F = np.asarray(mesh.triangles, dtype=np.int64).copy()
    return V, F, np.asarray(density, dtype=np.float64).copy()


def evaluate(source_points, target_points, *, transform, max_distance):
    """Fitness and inlier RMSE of ``transform`` (source to target) without moving anything.

    Returns
    -------
    fitness : float
    rmse : float
    """
    result = _reg.evaluate_registration(_pcd(source_points), _pcd(target_points), float(max_distance),
                                        np.asarray(transform, np.float64))
    return float(result.fitness), float(result.inlier_rmse)


def fpfh_features(P, N, *, radius, max_nn=100):
    """Fast point feature histograms (Rusu et al. 2009) of an oriented cloud.

    Parameters
    ----------
    P : (n, 3) float
    N : (n, 3) float
        Unit normals (FPFH is built from the angles between them).
    radius : float
        Neighbourhood radius (mm); at most ``max_nn`` neighbours.

    Returns
    -------
    features : (n, 33) float64
    """
    feature = _reg.compute_fpfh_feature(_pcd(P, N), o3d.geometry.KDTreeSearchParamHybrid(
        radius=float(radius), max_nn=int(max_nn)))
    return np.asarray(feature.data, dtype=np.float64).T.copy()

