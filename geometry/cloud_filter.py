"""Per-view point cloud clean-up before registration: outliers out, even density, oriented normals.

A view is a dict of arrays: ``"points"`` (n, 3) in mm, optional ``"normals"`` and ``"colors"``.
The order of the steps is chosen for speed on million-point views: voxel averaging first (it
shrinks the cloud tenfold and averages the depth noise), then statistical and radius outlier
removal on the smaller cloud (an isolated outlier stays an isolated voxel, so it is still found),
then normals fitted to the cleaned points and flipped toward the camera, the one orientation a
scanner knows for sure (global orientation by tangent-plane propagation is slow and fragile).
The cloud's own normals are used only to orient the fitted ones when no camera is known.
"""
from __future__ import annotations

import numpy as np

from . import open3d_cloud as o3c
from .errors import InputError

__all__ = ["filter_view", "default_voxel"]


def default_voxel(points, *, target_points=60000):
    """A voxel edge (mm) that leaves about ``target_points`` points of a view's surface.

    The view's surface area is estimated from its bounding box as a half shell, which is the
    right order of magnitude for one view of a compact object.
    """
    P = np.asarray(points, dtype=np.float64)
    extent = np.ptp(P, axis=0)
    a, b, c = np.sort(extent)[::-1]
    area = max(a * b + 0.5 * (a * c + b * c), 1e-12)
    return float(np.sqrt(area / target_points))


def filter_view(view, *, voxel, camera=None, neighbours=20, std_ratio=3.0, radius_factor=5.0,
                min_radius_points=3, normal_radius_factor=5.0, normals="fit", name="view"):
    """Clean one view: voxel averaging, statistical and radius outlier removal, oriented normals.

    Parameters
    ----------
    view : dict
        ``"points"`` (n, 3) float, optional ``"normals"`` (n, 3) and ``"colors"`` (n, 3) in [0, 1].
    voxel : float
        Voxel edge (mm); also the scale of the outlier and normal neighbourhoods.
    camera : (3,) float, optional
        The camera position in the view's frame. Normals are flipped to face it. Without it the
        view's own normals decide the orientation (if it has none: facing away from the
        centroid, right only for convex objects).
    neighbours, std_ratio : statistical outlier removal settings (Open3D's).
    radius_factor, min_radius_points : a point needs ``min_radius_points`` neighbours within
        ``radius_factor * voxel``. (3 voxels and 4 points also removed the sparse points of
        surfaces seen at grazing angles: 2.5% of the seen area on simulated scans.)
    normal_radius_factor : normals are fitted over ``normal_radius_factor * voxel`` (at most 30
        neighbours). Over 2.5 voxels, grazing surfaces sampled in scan lines got normals across the
        lines, and Poisson then missed several millimetres there.
    normals : {"fit", "given"}
        "fit" fits normals to the cleaned points (the default: the same whatever the source);
        "given" keeps the view's own normals (voxel-averaged) where it has them.
    name : str
        How errors name the view.

    Returns
    -------
    out : dict
        ``"points"``, ``"normals"``, ``"colors"`` (or None) and ``"stats"`` (point counts after each
        step). The input is not modified.

    Raises
    ------
    InputError
        If the view holds no finite points, or nothing survives the filters.
    """
    P = np.asarray(view["points"], dtype=np.float64)
    N = view.get("normals")
    C = view.get("colors")
    N = None if N is None else np.asarray(N, dtype=np.float64)
    C = None if C is None else np.asarray(C, dtype=np.float64)
    stats = {"input": int(len(P))}
    finite = np.isfinite(P).all(1)
    if N is not None:
        N = np.where(np.isfinite(N), N, 0.0)
    P, N, C = P[finite], None if N is None else N[finite], None if C is None else C[finite]
    if len(P) == 0:
        raise InputError(f"{name} holds no points", hint="re-scan this view or leave it out")
    P, N, C = o3c.voxel_downsample(P, N, C, voxel=voxel)
    stats["voxel"] = int(len(P))
    keep = o3c.statistical_inliers(P, neighbours=neighbours, std_ratio=std_ratio)
    P, N, C = _take(P, N, C, keep)
    keep = o3c.radius_inliers(P, radius=radius_factor * voxel, min_points=min_radius_points)
    P, N, C = _take(P, N, C, keep)
    stats["inliers"] = int(len(P))
    if len(P) < 10:
        raise InputError(f"{name}: only {len(P)} points are left after removing outliers",
                         hint="the view is empty or pure noise: re-scan it or leave it out")
    toward = None if camera is None else np.asarray(camera, dtype=np.float64)
    if N is not None and normals == "given":
        fitted = N.copy()
        bad = np.linalg.norm(fitted, axis=1) < 0.5  # opposite normals averaged away in a voxel
        if bad.any():
            fitted[bad] = o3c.estimate_normals(P, radius=normal_radius_factor * voxel, toward=None)[bad]
        if toward is not None:
            flip = np.einsum("ij,ij->i", fitted, toward[None, :] - P) < 0
            fitted[flip] *= -1
    else:
        fitted = o3c.estimate_normals(P, radius=normal_radius_factor * voxel, toward=toward)
        if toward is None:
            ref = N if N is not None else P - P.mean(0)
            flip = np.einsum("ij,ij->i", fitted, ref) < 0
            fitted[flip] *= -1
    return {"points": P, "normals": fitted, "colors": C, "stats": stats}


def _take(P, N, C, keep):
    return P[keep], None if N is None else N[keep], None if C is None else C[keep]
