"""Triangulate decoded projector coordinates into points, in millimetres, in the camera frame.

With columns only, each camera pixel's ray is intersected with the surface of projector points whose
*distorted* column is the decoded one: a plane when the projector has no distortion, slightly curved
otherwise. The intersection is found exactly by Newton's method along the camera ray, starting from the
ideal plane (two or three iterations reach 1e-9 px). When rows are decoded too, the point is still found
from the column (the row direction is nearly parallel to the epipolar lines and carries little depth),
and the row is used to reject points whose decoded row disagrees with where the point projects
(``method="plane"``); ``method="ray"`` takes the midpoint of the camera and projector rays instead.

Outliers rejected: non-converged or behind-the-device solutions, points whose decoded row disagrees,
points with too few neighbours at a similar depth (isolated noise) and points on the border of the
decoded region or next to a depth step (flying pixels: a pixel straddling a silhouette, a shadow
border or a step mixes both sides).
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
    the row). Analytic for the 5-term model (k1, k2, p1, p2, k3); others by a finite difference.
    Constants are Python floats so that float32 input stays float32 (NumPy 2 promotion rules)."""
    K = [[float(v) for v in row] for row in proj.K]
    k = [0.0] * 12
    k[:proj.dist.size] = [float(v) for v in proj.dist]
    iz = 1.0 / Y[2]
    x = Y[0] * iz
    y = Y[1] * iz
    if any(k[5:]):
        xd = proj.distort_normalized(np.stack([x, y], 1))
        u = K[0][0] * xd[:, 0] + K[0][1] * xd[:, 1] + K[0][2]
        h = 1e-3
        Y2 = [a + h * b for a, b in zip(Y, dY)]
        xd2 = proj.distort_normalized(np.stack([Y2[0] / Y2[2], Y2[1] / Y2[2]], 1))
        u2 = K[0][0] * xd2[:, 0] + K[0][1] * xd2[:, 1] + K[0][2]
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
    if K[0][1]:
        yd = y * rad + p1 * (r2 + 2 * yy) + 2 * p2 * xy
        dyd = cross * dx + (rad + 2 * yy * rad_r + 6 * p1 * y + 2 * p2 * x) * dy
        return K[0][0] * xd + K[0][1] * yd + K[0][2], K[0][0] * dxd + K[0][1] * dyd, yd
    return K[0][0] * xd + K[0][2], K[0][0] * dxd, None


def _row_of(proj, Y):
    """Distorted projector row of projector-frame points ``Y = (X, Y, Z)`` (three (n,) arrays)."""
    x, y = Y[0] / Y[2], Y[1] / Y[2]
    xd = proj.distort_normalized(np.stack([x, y], axis=1).astype(np.float64))
    return proj.K[1, 1] * xd[:, 1] + proj.K[1, 2]


def _newton_columns(proj, t, dY, columns, iterations=8, tol_step=1e-6, tol_resid=1e-3, s0=None, need_row=True):
    """Newton's method along rays ``s -> dY * s + t`` (projector frame, three (n,) component arrays,
    any float type) for the distorted column ``columns``, from ``s0`` (default: the column's plane
    without distortion). Pixels leave the iteration once their step is below ``tol_step`` (mm):
    Newton converges quadratically here (the column changes smoothly along the ray, curvature of the
    order of 1 / depth), so after a step ``h`` the error left is about ``h^2 / depth``: a 0.2 mm step
    leaves 1e-4 mm.

    Returns ``(s, row_at)``: NaN where there is no solution; ``row_at`` (the projector row where the
    solution lands) is None unless ``need_row``."""
    dt = dY[0].dtype
    K = proj.K
    tt = [dt.type(v) for v in t]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if s0 is None:
            x0 = (columns - dt.type(K[0, 2])) / dt.type(K[0, 0])
            s = (x0 * tt[2] - tt[0]) / (dY[0] - x0 * dY[2])
        else:
            s = np.array(s0, dtype=dt)
        resid = np.full(len(s), np.nan, dt)
        active = None
        for _ in range(iterations):
            if active is None:
                dYa, sa, ca = dY, s, columns
            else:
                dYa, sa, ca = [d[active] for d in dY], s[active], columns[active]
            Y = (dYa[0] * sa + tt[0], dYa[1] * sa + tt[1], dYa[2] * sa + tt[2])
            u, du, _ = _column_and_slope(proj, Y, dYa)
            r = u - ca
            step = r / du
            if active is None:
                s = sa - step
                resid = r
                active = np.flatnonzero(np.abs(step) >= tol_step)  # NaN drops out (no solution)
            else:
                s[active] = sa - step
                resid[active] = r
                active = active[np.abs(step) >= tol_step]
            if active.size == 0:
                break
        z = dY[2] * s + tt[2]
        # a converged pixel's last step was below tol_step: the residual before it bounds the error
        bad = ~(np.abs(resid) < tol_resid) | ~(s > 0) | ~(z > 0)
        bad[active] = True  # not converged within the iterations
        s = np.where(bad, np.nan, s)
        row_at = None
        if need_row:
            row_at = _row_of(proj, (dY[0] * s + tt[0], dY[1] * s + tt[1], z))
    return s, row_at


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
#: Depths (mm along the ray) at which the per-pixel start s(u) = (a + b u) / (1 + c u) is exact.
_FIT_DEPTHS = (280.0, 420.0, 650.0)


def _cached_rays(rig: RigGeometry):
    """Per-pixel data computed once per rig: float32 camera rays in the camera frame (three (n,)
    arrays), in the projector frame (three (n,) arrays), and the coefficients ``(a, b, c)`` of
    ``s(u) = (a + b u) / (1 + c u)``, the distance along the ray to projector column ``u``. The
    rational form is exact without projector distortion and within a small fraction of a millimetre
    with it, so one Newton step finishes the job. float32 keeps the points within 1e-4 mm."""
    entry = _RAY_CACHE.get(rig)
    if entry is None:
        r = rig.camera.pixel_rays.reshape(-1, 3)
        rp = r @ rig.R_proj_from_cam.T
        t = rig.t_proj_from_cam
        s_i, u_i = [], []
        for depth in _FIT_DEPTHS:
            Y = rp * depth + t
            with np.errstate(divide="ignore", invalid="ignore"):
                u_i.append(rig.projector.project(Y)[:, 0])
            s_i.append(np.full(len(r), depth))
        # a + b u_i - c s_i u_i = s_i (i = 1..3); subtracting the first equation leaves 2 x 2
        (s1, s2, s3), (u1, u2, u3) = s_i, u_i
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            p11, p12, q1 = u2 - u1, -(s2 * u2 - s1 * u1), s2 - s1
            p21, p22, q2 = u3 - u1, -(s3 * u3 - s1 * u1), s3 - s1
            det = p11 * p22 - p12 * p21
            bb = (q1 * p22 - p12 * q2) / det
            cc = (p11 * q2 - q1 * p21) / det
            aa = s1 - bb * u1 + cc * s1 * u1
        coef = (aa, bb, cc)
        f32 = np.float32
        entry = (tuple(np.ascontiguousarray(r[:, i], dtype=f32) for i in range(3)),
                 tuple(np.ascontiguousarray(rp[:, i], dtype=f32) for i in range(3)),
                 tuple(np.ascontiguousarray(c, dtype=f32) for c in coef))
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


def _neighbours(rows, cols):
    """Indices (into the point list, -1 where none) of the right, left, down and up neighbours of
    points at pixels ``(rows, cols)``; works inside the bounding box of the points only."""
    if len(rows) == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty, empty
    r0, c0 = rows.min(), cols.min()
    h, w = rows.max() - r0 + 1, cols.max() - c0 + 1
    grid = np.full((h + 2, w + 2), -1, np.int32)  # padded: every neighbour lookup stays in range
    rr, cc = rows - r0 + 1, cols - c0 + 1
    grid[rr, cc] = np.arange(len(rows), dtype=np.int32)
    pos = rr * (w + 2) + cc
    flat = grid.ravel()
    return flat[pos + 1], flat[pos - 1], flat[pos + w + 2], flat[pos - w - 2]


def _normals(X, right, left, down, up):
    """Normals of points ``X = (x, y, z)`` (three (n + 1,) arrays, the last entry NaN so that index
    -1 means "no neighbour") from neighbour differences, central where both neighbours exist, one-sided
    otherwise; facing the camera at the origin. NaN where a direction has no neighbour at all."""
    def grad(a, b):
        g = [c[a] - c[b] for c in X]
        bad = np.flatnonzero(np.isnan(g[0]))
        if bad.size:
            ia, ib = a[bad], b[bad]
            fwd = [c[ia] - c[bad] for c in X]
            bwd = [c[bad] - c[ib] for c in X]
            use_bwd = np.isnan(fwd[0])
            for k in range(3):
                g[k][bad] = np.where(use_bwd, bwd[k], fwd[k])
        return g

    gx, gy = grad(right, left), grad(down, up)
    n0 = gx[1] * gy[2] - gx[2] * gy[1]
    n1 = gx[2] * gy[0] - gx[0] * gy[2]
    n2 = gx[0] * gy[1] - gx[1] * gy[0]
    n = len(n0)
    facing = n0 * X[0][:n] + n1 * X[1][:n] + n2 * X[2][:n]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1 / np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    inv = np.where(facing > 0, -inv, inv)
    return np.stack([n0 * inv, n1 * inv, n2 * inv], axis=1)


def triangulate(maps: PhaseMaps, rig: RigGeometry, *, method: str = "plane", max_row_error: float = 2.0,
                max_ray_gap: float = 1.0, jump_pixels: float = 12.0, min_neighbours: int = 2,
                reject_edges: bool = True, return_map: bool = False):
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
    reject_edges : bool
        Also reject points whose 4-neighbours are not all decoded and at a similar depth: on a
        silhouette, a shadow border or a depth step a real pixel integrates both sides and
        triangulates between them (a "flying pixel"). Costs a one-pixel band along the borders of
        the decoded region. Needs ``min_neighbours > 0``.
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
    rays_cam, rays_proj, start = _cached_rays(rig)
    rays = [c[idx] for c in rays_cam]
    rejected = {}
    if method == "plane":
        cols = maps.column.ravel()[idx].astype(np.float32)
        a, b, c = (x[idx] for x in start)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            s0 = (a + b * cols) / (1 + c * cols)
        s, row_at = _newton_columns(rig.projector, rig.t_proj_from_cam, tuple(x[idx] for x in rays_proj), cols,
                                    tol_step=0.2, tol_resid=np.inf, s0=s0, need_row=maps.row is not None)
        ok = np.isfinite(s)
        rejected["no_solution"] = int((~ok).sum())
        if maps.row is not None:
            bad_row = ok & ~(np.abs(row_at - maps.row.ravel()[idx]) <= max_row_error)
            rejected["row_disagrees"] = int(bad_row.sum())
            ok &= ~bad_row
        X = [r * s for r in rays]
    else:
        rays64 = np.stack(rays, axis=1).astype(np.float64)
        rays64 /= np.linalg.norm(rays64, axis=1, keepdims=True)
        P, gap, front = _ray_midpoints(rig, rays64, maps.column.ravel()[idx], maps.row.ravel()[idx])
        ok = front & np.isfinite(gap)
        rejected["no_solution"] = int((~ok).sum())
        bad_gap = ok & ~(gap <= max_ray_gap)
        rejected["ray_gap"] = int(bad_gap.sum())
        ok &= ~bad_gap
        X = [P[:, k].astype(np.float32) for k in range(3)]
    if not ok.all():
        idx = idx[ok]
        X = [x[ok] for x in X]
    nan = np.full(1, np.nan, np.float32)
    X = [np.concatenate([x, nan]) for x in X]  # the extra entry answers the neighbour index -1
    rr, cc = np.divmod(idx, w)
    right, left, down, up = _neighbours(rr, cc)
    keep = np.ones(len(idx), bool)
    if min_neighbours > 0:
        z = X[2]
        zs = z[:-1]
        tol = np.float32(jump_pixels / cam.K[0, 0]) * zs
        with np.errstate(invalid="ignore"):
            gaps = [np.abs(z[nb] - zs) for nb in (right, left, down, up)]  # NaN where no neighbour
            support = sum((g <= tol).astype(np.int8) for g in gaps)
            lonely = support < min_neighbours
            if reject_edges:
                # A pixel on the edge of the decoded region (silhouette, shadow border) or next to a
                # depth step integrates two different things and triangulates between them.
                lonely |= sum((~(g <= tol)).astype(np.int8) for g in gaps) > 0
        rejected["outliers"] = int(lonely.sum())
        for x in X:
            x[:-1][lonely] = np.nan
        keep &= ~lonely
    normals = _normals(X, right, left, down, up)
    good = keep & np.isfinite(normals[:, 0])
    rejected["no_normal"] = int((keep & ~good).sum())
    idx, rr, cc = idx[good], rr[good], cc[good]
    points = np.stack([x[:-1][good] for x in X], axis=1).astype(np.float64)
    mean = maps.mean.ravel()[idx]
    top = np.percentile(mean[:: max(1, mean.size // 20000)], 99.5) if mean.size else 1.0
    grey = np.clip(mean / max(float(top), 1e-6), 0, 1).astype(np.float32)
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
