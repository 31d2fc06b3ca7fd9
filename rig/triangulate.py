"""Triangulate decoded projector coordinates into points, in millimetres, in the camera frame.

With columns only, each camera pixel's ray is intersected with the surface of projector points whose
*distorted* column is the decoded one: a plane when the projector has no distortion, slightly curved
otherwise. The intersection is found exactly by Newton's method along the camera ray, starting from the
ideal plane (two or three iterations reach 1e-9 px). When rows are decoded too, the point is still found
from the column (the row direction is nearly parallel to the epipolar lines and carries little depth),
and the row is used to reject points whose decoded row disagrees with where the point projects
(``method="plane"``); ``method="ray"`` takes the midpoint of the camera and projector rays instead.

Outliers rejected: non-converged or behind-the-device solutions, points whose decoded row disagrees,
and points with too few neighbours at a similar depth (flying pixels at silhouettes, isolated noise).
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np

from geometry.errors import InputError

from .camera_model import RigGeometry
from .phase_decode import PhaseMaps


@dataclass(frozen=True, eq=False)
class PointCloud:
    """Triangulated points of one view.

    Attributes
    ----------
    points : (n, 3) float64
        Millimetres, in the frame they were asked in (camera frame from :func:`triangulate`).
    normals : (n, 3) float64
        Unit normals facing the camera.
    colors : (n, 3) float32
        Grey texture in [0, 1], repeated in R, G, B.
    pixels : (n, 2) int32
        ``(row, column)`` of the camera pixel of each point.
    quality : (n,) float32
        Modulation-to-noise ratio of the pixel (see :class:`rig.phase_decode.PhaseMaps`).
    stats : dict
    """

    points: np.ndarray
    normals: np.ndarray
    colors: np.ndarray
    pixels: np.ndarray
    quality: np.ndarray
    stats: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.points)

    def transformed(self, R: np.ndarray, t: np.ndarray) -> "PointCloud":
        """The cloud in another frame: ``X' = R X + t`` (normals rotated)."""
        return PointCloud(self.points @ R.T + t, self.normals @ R.T, self.colors, self.pixels, self.quality,
                          dict(self.stats))


def _column_and_slope(proj, Y, dY):
    """Distorted projector column ``u`` of projector-frame points ``Y = (X, Y, Z)`` (three (n,)
    arrays), its derivative along ``dY`` (three (n,) arrays), and the distorted normalised ``y`` (for
    the row). Analytic for the 5-term model (k1, k2, p1, p2, k3); others by a finite difference."""
    K = proj.K
    k = np.zeros(12)
    k[:proj.dist.size] = proj.dist
    iz = 1.0 / Y[2]
    x = Y[0] * iz
    y = Y[1] * iz
    if np.any(k[5:]):
        xd = proj.distort_normalized(np.stack([x, y], 1))
        u = K[0, 0] * xd[:, 0] + K[0, 1] * xd[:, 1] + K[0, 2]
        h = 1e-3
        Y2 = [a + h * b for a, b in zip(Y, dY)]
        xd2 = proj.distort_normalized(np.stack([Y2[0] / Y2[2], Y2[1] / Y2[2]], 1))
        u2 = K[0, 0] * xd2[:, 0] + K[0, 1] * xd2[:, 1] + K[0, 2]
        return u, (u2 - u) / h, xd[:, 1]
    k1, k2, p1, p2, k3 = k[:5]
    xx, yy, xy = x * x, y * y, x * y
    r2 = xx + yy
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    rad_r = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d rad / d r^2
    xd = x * rad + 2 * p1 * xy + p2 * (r2 + 2 * xx)
    cross = 2 * xy * rad_r + 2 * p1 * x + 2 * p2 * y  # d xd / dy = d yd / dx
    dx = (dY[0] - x * dY[2]) * iz
    dy = (dY[1] - y * dY[2]) * iz
    dxd = (rad + 2 * xx * rad_r + 2 * p1 * y + 6 * p2 * x) * dx + cross * dy
    if K[0, 1]:
        yd = y * rad + p1 * (r2 + 2 * yy) + 2 * p2 * xy
        dyd = cross * dx + (rad + 2 * yy * rad_r + 6 * p1 * y + 2 * p2 * x) * dy
        return K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[0, 0] * dxd + K[0, 1] * dyd, yd
    return K[0, 0] * xd + K[0, 2], K[0, 0] * dxd, (y, rad, xy, r2, yy)


def _newton_columns(proj, t, dY, columns, iterations=8, tol_step=1e-6, tol_resid=1e-3):
    """Newton's method along rays ``s -> dY * s + t`` (projector frame, three (n,) component arrays,
    any float type) for the distorted column ``columns``. Returns ``(s, row_at)``, NaN where none."""
    dt = dY[0].dtype
    K = proj.K
    tt = [dt.type(v) for v in t]
    x0 = (columns - dt.type(K[0, 2])) / dt.type(K[0, 0])
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        s = (x0 * tt[2] - tt[0]) / (dY[0] - x0 * dY[2])
        for _ in range(iterations):
            Y = (dY[0] * s + tt[0], dY[1] * s + tt[1], dY[2] * s + tt[2])
            u, du, yinfo = _column_and_slope(proj, Y, dY)
            resid = u - columns
            step = resid / du
            s = s - step
            if not np.nanmax(np.abs(step), initial=0.0) >= tol_step:
                break
        if isinstance(yinfo, tuple):  # the row only where needed: y_d of the 5-term model
            y, rad, xy, r2, yy = yinfo
            k = np.zeros(5)
            k[:min(proj.dist.size, 5)] = proj.dist[:5]
            yinfo = y * rad + dt.type(k[2]) * (r2 + 2 * yy) + dt.type(2 * k[3]) * xy
        row_at = dt.type(K[1, 1]) * yinfo + dt.type(K[1, 2])
        # the last step moved s by less than tol_step: the residual before it bounds the error
        bad = ~(np.abs(resid) < tol_resid) | ~(s > 0) | ~(Y[2] > 0)
    return np.where(bad, np.nan, s), row_at


def intersect_columns(rig: RigGeometry, rays_cam: np.ndarray, columns: np.ndarray, *, iterations: int = 8):
    """Distance along each camera ray to the surface of projector column ``columns`` (float64).

    Parameters
    ----------
    rig : RigGeometry
    rays_cam : (n, 3) float
        Unit camera rays (from the camera centre, the camera frame's origin).
    columns : (n,) float
        Decoded projector columns (distorted pixels).

    Returns
    -------
    s : (n,) float
        Ray parameter (mm along the unit ray), NaN where no solution in front of both devices.
    row_at : (n,) float
        The projector row where the solution projects (for the row consistency check).
    """
    Rd = np.asarray(rays_cam, float) @ rig.R_proj_from_cam.T  # ray directions in the projector frame
    dY = tuple(np.ascontiguousarray(Rd[:, i]) for i in range(3))
    return _newton_columns(rig.projector, rig.t_proj_from_cam, dY, np.asarray(columns, float), iterations)


_RAY_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _cached_rays(rig: RigGeometry):
    """float32 camera rays of every pixel, in the camera frame (n, 3) and in the projector frame (three
    (n,) arrays): computed once per rig. float32 keeps the points within 1e-4 mm and halves the work."""
    entry = _RAY_CACHE.get(rig)
    if entry is None:
        r = rig.camera.pixel_rays.reshape(-1, 3)
        rp = r @ rig.R_proj_from_cam.T
        entry = (r.astype(np.float32), tuple(np.ascontiguousarray(rp[:, i], dtype=np.float32) for i in range(3)))
        _RAY_CACHE[rig] = entry
    return entry


def _ray_midpoints(rig: RigGeometry, rays_cam, columns, rows):
    proj = rig.projector
    d_p = proj.rays(np.stack([columns, rows], axis=1)) @ rig.R_proj_from_cam  # to the camera frame
    c_p = rig.projector_center_cam
    # closest points of X = s d and X = c_p + q d_p
    b = np.einsum("ij,ij->i", rays_cam, d_p)
    e = rays_cam @ c_p
    f = d_p @ c_p
    den = 1 - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (e - b * f) / den
        q = (b * e - f) / den
    X1 = rays_cam * s[:, None]
    X2 = c_p + d_p * q[:, None]
    gap = np.linalg.norm(X1 - X2, axis=1)
    X = 0.5 * (X1 + X2)
    return X, gap, (s > 0) & (q > 0)


def _neighbours(rows, cols, shape):
    """Indices (into the point list, -1 where none) of the right, left, down and up neighbours of
    points at pixels ``(rows, cols)`` of an image of ``shape``."""
    h, w = shape
    grid = np.full((h + 2, w + 2), -1, np.int64)  # padded: every neighbour lookup stays in range
    grid[rows + 1, cols + 1] = np.arange(len(rows))
    pos = (rows + 1) * (w + 2) + (cols + 1)
    flat = grid.ravel()
    return flat[pos + 1], flat[pos - 1], flat[pos + w + 2], flat[pos - w - 2]


def _normals(X, right, left, down, up):
    """Normals of points ``X`` (n, 3) from neighbour differences (central where both exist), facing
    the camera at the origin; NaN where a direction has no neighbour at all. ``X`` has a NaN row
    appended for the index -1."""
    Xs = X[:-1]

    def grad(a, b):
        Pa, Pb = X[a], X[b]
        g = Pa - Pb
        bad = np.isnan(g[:, 0])
        if bad.any():
            fwd = Pa[bad] - Xs[bad]
            bwd = Xs[bad] - Pb[bad]
            g[bad] = np.where(np.isnan(fwd[:, :1]), bwd, fwd)
        return g

    gx, gy = grad(right, left), grad(down, up)
    n = np.cross(gx, gy)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    flip = np.einsum("ij,ij->i", n, Xs) > 0
    n[flip] *= -1
    return n


def triangulate(maps: PhaseMaps, rig: RigGeometry, *, method: str = "plane", max_row_error: float = 2.0,
                max_ray_gap: float = 1.0, jump_pixels: float = 12.0, min_neighbours: int = 2,
                return_map: bool = False):
    """Points from decoded maps.

    Parameters
    ----------
    maps : PhaseMaps
        From :func:`rig.phase_decode.decode_phase`; its image size must be the camera's.
    rig : RigGeometry
        Calibration of the camera and projector.
    method : {"plane", "ray"}
        Column surface (default) or the midpoint of camera and projector rays (needs rows).
    max_row_error : float
        With rows and ``method="plane"``: largest accepted disagreement (projector pixels) between
        the decoded row and where the point projects.
    max_ray_gap : float
        With ``method="ray"``: largest accepted distance (mm) between the two rays.
    jump_pixels : float
        Neighbours count as support when their depth differs by at most this many pixel footprints
        (``z / f`` mm each).
    min_neighbours : int
        Fewest supporting 4-neighbours a point needs (0 keeps everything).
    return_map : bool
        Also return the organised ``(h, w, 3)`` point map (NaN where rejected).

    Returns
    -------
    PointCloud, or (PointCloud, (h, w, 3) float64) with ``return_map``.
    """
    if rig is None:
        raise InputError("no calibration given: the rig geometry is needed to triangulate",
                         hint="run `rig calibrate` or pass calibration.json")
    if maps is None:
        raise InputError("no decoded phase maps to triangulate")
    cam = rig.camera
    h, w = maps.valid.shape
    if (w, h) != tuple(cam.size):
        raise InputError(f"the decoded images are {w}x{h} but the calibrated camera is {cam.size[0]}x{cam.size[1]}",
                         hint="use the calibration made for this camera mode")
    if method not in ("plane", "ray"):
        raise InputError(f"unknown triangulation method {method!r}; use 'plane' or 'ray'")
    if method == "ray" and maps.row is None:
        raise InputError("triangulating by rays needs decoded rows", hint="capture with rows or use method='plane'")
    idx = np.flatnonzero(maps.valid.ravel())
    rays32, rays_proj = _cached_rays(rig)
    rays = rays32[idx]
    rejected = {}
    if method == "plane":
        cols = maps.column.ravel()[idx].astype(np.float32)
        s, row_at = _newton_columns(rig.projector, rig.t_proj_from_cam, tuple(c[idx] for c in rays_proj), cols,
                                    tol_step=1e-4, tol_resid=2e-2)
        X = rays * s[:, None]
        ok = np.isfinite(s)
        rejected["no_solution"] = int((~ok).sum())
        if maps.row is not None:
            bad_row = ok & ~(np.abs(row_at - maps.row.ravel()[idx]) <= max_row_error)
            rejected["row_disagrees"] = int(bad_row.sum())
            ok &= ~bad_row
    else:
        rays64 = rays.astype(np.float64)
        rays64 /= np.linalg.norm(rays64, axis=1, keepdims=True)
        X, gap, front = _ray_midpoints(rig, rays64, maps.column.ravel()[idx], maps.row.ravel()[idx])
        ok = front & np.isfinite(gap)
        rejected["no_solution"] = int((~ok).sum())
        bad_gap = ok & ~(gap <= max_ray_gap)
        rejected["ray_gap"] = int(bad_gap.sum())
        ok &= ~bad_gap
        X = X.astype(np.float32)
    idx = idx[ok]
    X = np.concatenate([X[ok], np.full((1, 3), np.nan, X.dtype)])  # the extra row answers index -1
    rr, cc = np.divmod(idx, w)
    right, left, down, up = _neighbours(rr, cc, (h, w))
    keep = np.ones(len(idx), bool)
    if min_neighbours > 0:
        z = X[:, 2]
        tol = np.float32(jump_pixels / cam.K[0, 0]) * z[:-1]
        with np.errstate(invalid="ignore"):
            support = sum((np.abs(z[nb] - z[:-1]) <= tol).astype(np.int8) for nb in (right, left, down, up))
        lonely = support < min_neighbours
        rejected["outliers"] = int(lonely.sum())
        X[:-1][lonely] = np.nan
        keep &= ~lonely
    normals = _normals(X, right, left, down, up)
    good = keep & np.isfinite(normals[:, 0])
    rejected["no_normal"] = int((keep & ~good).sum())
    idx, rr, cc = idx[good], rr[good], cc[good]
    mean = maps.mean.ravel()[idx]
    top = np.percentile(mean[:: max(1, mean.size // 20000)], 99.5) if mean.size else 1.0
    grey = np.clip(mean / max(float(top), 1e-6), 0, 1).astype(np.float32)
    points = X[:-1][good].astype(np.float64)
    cloud = PointCloud(points=points, normals=normals[good].astype(np.float64),
                       colors=np.repeat(grey[:, None], 3, axis=1),
                       pixels=np.stack([rr, cc], axis=1).astype(np.int32),
                       quality=maps.quality.ravel()[idx],
                       stats={"points": int(good.sum()), "decoded_pixels": int(maps.valid.sum()), "rejected": rejected,
                              "method": method})
    if return_map:
        full = np.full((h * w, 3), np.nan)
        full[idx] = points
        return cloud, full.reshape(h, w, 3)
    return cloud
