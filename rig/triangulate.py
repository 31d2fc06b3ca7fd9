"""Triangulate decoded projector coordinates into points, in millimetres, in the camera frame.

A camera pixel's ray images in the projector as a straight line of its normalised image plane (the
epipolar line, from the ray's vanishing point along the epipole's direction). The point is where
along that line the decoded projector pixel is best matched: Gauss-Newton in the line's parameter
minimises ``(u - column)^2 / sigma_u^2 + (v - row)^2 / sigma_v^2`` through the projector's
distortion, each coordinate weighted by its predicted spread (``coord_std``, ``row_std``, or a
whole-pixel code's quantum). How much depth each coordinate carries is in that solve: the one that
moves fastest along the line (the column for a projector beside the camera, the row for one above,
both for one diagonal to it; about ``z^2 / (f_p b)`` mm a pixel, ``b`` the baseline's component
along that axis) dominates, so any layout works, and with columns only it is the column surface's
intersection. Along the line both coordinates are nearly linear in its parameter, so the solve is as
well posed at 100 mm as at several metres; two or three steps reach float32's resolution. The depth
follows in closed form (float64). ``method="ray"`` takes the midpoint of the camera and projector
rays instead.

Outliers rejected, each counted (``stats["rejected"]``, :data:`REJECTION_CODES`): solutions behind a
device or that do not converge; with rows, decoded pixels off the epipolar line by more than the
data's own spread (a robust fit of that distance over the image, so that a calibration slightly off
moves the bulk, not the verdict; for a projector beside the camera it is the row's miss); depth
steps between neighbours, judged by *both* their predicted depth spreads (a few pixel footprints
plus four times the spread of their difference), the less certain of the two dropped (both when
they are alike), and points with too few neighbours at a similar depth; and flying pixels on the
border of the decoded region, where its depth steps off the surface its inner neighbours continue
or the surface is steeper than about 60 degrees from the view (a silhouette or a shadow border
mixes both sides), not where only the light changes (a chessboard's black squares that did not
decode). Holes of a pixel or two inside the decoded region are not borders. Normals come from the
neighbours' differences, or, where a point lacks them, from the plane of its 5 x 5 window.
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


def _distorted_column(proj, x, y):
    """Distorted projector column of normalised points ``(x, y)`` ((n,) arrays), with its partial
    derivatives ``du/dx`` and ``du/dy``, and the distorted row: the column's part of
    :func:`_distorted_uv`."""
    u, v, ux, uy, _, _ = _distorted_uv(proj, x, y)
    return u, ux, uy, v


def _solve_columns(proj, t, dY, columns, *, iterations: int = 12, tol_px: float = 1e-4, max_resid_px: float = 2e-3):
    """Where rays ``s -> dY * s + t`` (projector frame; three (n,) component arrays, any float type)
    meet the surface of distorted projector column ``columns``.

    The ray's image in the projector's normalised plane is the line through its vanishing point
    ``v = (dY_x, dY_y) / dY_z`` along ``D = (t_x dY_z - dY_x t_z, t_y dY_z - dY_y t_z)``, so on it
    ``y = v_y + m (x - v_x)`` with ``m = D_y / D_x``. Newton's method solves ``u(x, y(x)) = column``
    for ``x`` from the undistorted guess; ``s = (x t_z - t_x) / (dY_x - x dY_z)`` closes it.

    Returns
    -------
    s : (n,) float
        Distance along the ray (the ray's unit), NaN where there is no solution in front of both
        devices or Newton did not settle within ``max_resid_px``.
    row_at : (n,) float
        The distorted projector row of the solution.
    du_ds : (n,) float
        How fast the column changes along the ray there (projector pixels per ray unit): the
        depth a column's uncertainty stands for is ``sigma_u / |du_ds|``.
    """
    dt = dY[0].dtype
    K = proj.K
    tx, ty, tz = (dt.type(v) for v in t)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        vx, vy = dY[0] / dY[2], dY[1] / dY[2]
        Dx = tx * dY[2] - dY[0] * tz
        Dy = ty * dY[2] - dY[1] * tz
        m = Dy / Dx
        x = ((columns - dt.type(K[0, 2])) / dt.type(K[0, 0])).astype(dt)
        resid = np.full(len(x), np.inf, dt)
        slope = np.ones(len(x), dt)
        active = np.arange(len(x))
        for _ in range(iterations):
            xa = x[active]
            ya = vy[active] + m[active] * (xa - vx[active])
            u, ux, uy, _ = _distorted_column(proj, xa, ya)
            g = u - columns[active]
            gp = ux + m[active] * uy
            step = g / gp
            x[active] = xa - step
            resid[active] = g
            slope[active] = gp
            active = active[~(np.abs(step * dt.type(K[0, 0])) < tol_px)]  # NaN stays active, then fails
            if active.size == 0:
                break
        y = vy + m * (x - vx)
        u, ux, uy, row_at = _distorted_column(proj, x, y)
        resid = u - columns
        # the closed form in float64: its denominator is small at long range (the ray and the
        # column plane nearly parallel), where float32 would lose the depth's last digits
        x64 = x.astype(np.float64)
        d0, d2 = dY[0].astype(np.float64), dY[2].astype(np.float64)
        s = (x64 * float(t[2]) - float(t[0])) / (d0 - x64 * d2)
        z_proj = d2 * s + float(t[2])
        # Converged or not, the residual decides: in float32 the last steps can dither by an ulp
        # of the column (1e-4 px at 2000 px) without ever passing the step tolerance.
        bad = ~(np.abs(resid) <= max_resid_px) | ~(s > 0) | ~(z_proj > 0) | ~(dY[2] > 0) | ~np.isfinite(m)
        s = np.where(bad, np.nan, s)
        # dx/ds along the ray is -D_x / z_proj^2
        du_ds = (ux + m * uy).astype(np.float64) * (-Dx.astype(np.float64)) / (z_proj * z_proj)
    return s, np.where(bad, np.nan, row_at), du_ds


def _distorted_uv(proj, x, y):
    """Distorted projector pixel ``(u, v)`` of normalised points ``(x, y)`` ((n,) arrays) and the
    partial derivatives ``du/dx, du/dy, dv/dx, dv/dy``. Analytic for the 5-term model; others by
    finite differences. Python-float constants keep float32 input float32."""
    K = [[float(v) for v in row] for row in proj.K]
    k = [0.0] * 12
    k[:proj.dist.size] = [float(v) for v in proj.dist]
    if any(k[5:]):
        h = 1e-6

        def uv(xx, yy):
            d = proj.distort_normalized(np.stack([xx, yy], 1).astype(np.float64))
            return K[0][0] * d[:, 0] + K[0][1] * d[:, 1] + K[0][2], K[1][1] * d[:, 1] + K[1][2]

        u, v = uv(x, y)
        ua, va = uv(x + h, y)
        ub, vb = uv(x, y + h)
        out = (u, v, (ua - u) / h, (ub - u) / h, (va - v) / h, (vb - v) / h)
        return tuple(a.astype(x.dtype) for a in out)
    k1, k2, p1, p2, k3 = k[:5]
    xx, yy, xy = x * x, y * y, x * y
    r2 = xx + yy
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    rad_r = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d rad / d r^2
    xd = x * rad + 2 * p1 * xy + p2 * (r2 + 2 * xx)
    yd = y * rad + p1 * (r2 + 2 * yy) + 2 * p2 * xy
    cross = 2 * xy * rad_r + 2 * p1 * x + 2 * p2 * y  # d xd / dy = d yd / dx
    xd_x = rad + 2 * xx * rad_r + 2 * p1 * y + 6 * p2 * x
    yd_y = rad + 2 * yy * rad_r + 6 * p1 * y + 2 * p2 * x
    fx, sk, fy = K[0][0], K[0][1], K[1][1]
    return (fx * xd + sk * yd + K[0][2], fy * yd + K[1][2], fx * xd_x + sk * cross, fx * cross + sk * yd_y,
            fy * cross, fy * yd_y)


def _solve_weighted(proj, t, dY, columns, rows, w_col, w_row, *, iterations: int = 12, tol_px: float = 1e-4,
                    max_resid_px: float = 2e-3):
    """Where rays ``s -> dY * s + t`` (projector frame; three (n,) arrays) best meet the decoded
    projector pixel ``(columns, rows)``, each coordinate weighted by its inverse variance
    (``w_col``, ``w_row``: 1 / px^2; ``w_row`` 0 or ``rows`` None for columns only).

    The ray's image in the projector's normalised plane is the epipolar line ``q = V + lam E``
    (``V`` the ray's vanishing point, ``E`` the unit direction of ``D = t_xy dY_z - dY_xy t_z``).
    Gauss-Newton in ``lam`` minimises ``w_col (u(q) - column)^2 + w_row (v(q) - row)^2`` through the
    projector's distortion, from the undistorted weighted fit. Along the line both coordinates
    are nearly linear in ``lam`` whatever the layout, so this is as well posed with the projector
    beside, above or diagonal to the camera as the column solve is beside it. With columns only it
    is the column solve. ``s`` then follows in closed form (least squares over both coordinates
    of ``q``, in float64).

    Returns
    -------
    s : (n,) float64
        Distance along the ray, NaN where no solution in front of both devices or no convergence.
    du_ds, dv_ds : (n,) float (the rays' type)
        How fast the projector column and row change along the ray there (px per ray unit): the
        depth each coordinate carries.
    off_line : (n,) float
        Signed distance (projector px) of the decoded pixel from the ray's epipolar line: what no
        depth can explain (a misdecode or the calibration); the row's miss for a projector beside.
    """
    dt = dY[0].dtype
    f = dt.type
    K = proj.K
    tx, ty, tz = (f(v) for v in t)
    with_rows = rows is not None
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        vx, vy = dY[0] / dY[2], dY[1] / dY[2]
        Dx = tx * dY[2] - dY[0] * tz
        Dy = ty * dY[2] - dY[1] * tz
        nD = np.sqrt(Dx * Dx + Dy * Dy)
        ex, ey = Dx / nD, Dy / nD
        fx, fy = f(K[0, 0]), f(K[1, 1])
        yo = ((rows - f(K[1, 2])) / fy).astype(dt) if with_rows else None
        xo = ((columns - f(K[0, 2]) - (f(K[0, 1]) * yo if with_rows else 0)) / fx).astype(dt)
        wc = np.asarray(w_col, dt)
        wr = np.asarray(w_row, dt) if with_rows else None
        # the undistorted start: the weighted nearest point of the line
        a_c = wc * fx * fx * ex
        num = a_c * (xo - vx)
        den = a_c * ex
        if with_rows:
            a_r = wr * fy * fy * ey
            num = num + a_r * (yo - vy)
            den = den + a_r * ey
        lam = (num / den).astype(dt)
        n = len(lam)
        # what the last evaluation found, per ray: the line's pixel velocity, the residuals, the step
        Ju_all, Jv_all = np.zeros(n, dt), np.zeros(n, dt)
        rc_all, rr_all = np.zeros(n, dt), np.zeros(n, dt)
        moved_all = np.full(n, np.inf, dt)
        active = np.arange(n)
        eps4 = f(4 * np.finfo(dt).eps)
        for _ in range(iterations):
            la = lam[active]
            exa, eya = ex[active], ey[active]
            qxa, qya = vx[active] + la * exa, vy[active] + la * eya
            u, v, ux, uy, vx_, vy_ = _distorted_uv(proj, qxa, qya)
            Ju = ux * exa + uy * eya
            rc = columns[active] - u
            wca = wc[active]
            num = wca * Ju * rc
            den = wca * Ju * Ju
            if with_rows:
                Jv = vx_ * exa + vy_ * eya
                rr = rows[active] - v
                wra = wr[active]
                num = num + wra * Jv * rr
                den = den + wra * Jv * Jv
                speed = np.sqrt(Ju * Ju + Jv * Jv)
                Jv_all[active], rr_all[active] = Jv, rr
            else:
                speed = np.abs(Ju)
            step = num / den
            lam[active] = la + step
            moved = np.abs(step) * speed
            Ju_all[active], rc_all[active], moved_all[active] = Ju, rc, moved
            # settled: the step moves the point by under tol_px, or by no more than float32 can
            # resolve there (its last steps dither by an ulp of q without ever passing tol_px)
            resolution = eps4 * (np.abs(qxa) + np.abs(qya) + 1) * speed
            active = active[~(moved < np.maximum(f(tol_px), resolution))]  # NaN stays active, then fails
            if active.size == 0:
                break
        qx, qy = vx + lam * ex, vy + lam * ey
        Ju, Jv = Ju_all, Jv_all
        settled = moved_all <= max_resid_px
        if with_rows:
            # the last step runs along the line: the distance off it is the same before and after
            nJ = np.sqrt(Ju.astype(np.float64) ** 2 + Jv.astype(np.float64) ** 2)
            off_line = (rc_all.astype(np.float64) * Jv - rr_all.astype(np.float64) * Ju) / nJ
        else:
            off_line = np.full(n, np.nan)
        # s from both coordinates of q (least squares): well posed whichever way the line runs
        q64x, q64y = qx.astype(np.float64), qy.astype(np.float64)
        d0, d1, d2 = (c.astype(np.float64) for c in dY)
        ax, bx = d0 - q64x * d2, q64x * float(t[2]) - float(t[0])
        ay, by = d1 - q64y * d2, q64y * float(t[2]) - float(t[1])
        s = (ax * bx + ay * by) / (ax * ax + ay * ay)
        z_proj = d2 * s + float(t[2])
        bad = ~settled | ~(s > 0) | ~(z_proj > 0) | ~(dY[2] > 0) | ~np.isfinite(lam)
        s = np.where(bad, np.nan, s)
        # d lam / ds along the ray is -|D| / z_proj^2
        dlam_ds = (-nD.astype(np.float64) / (z_proj * z_proj)).astype(dt)
    return s, Ju * dlam_ds, Jv * dlam_ds, off_line


def _axis_weights(maps, idx):
    """Standard deviations (projector px) of the decoded column and row of pixels ``idx``.

    The column's is ``coord_std``, at least a uniform quantum's (``column_quantum / sqrt(12)``);
    the row's is ``row_std``, else the row quantum's (a whole-pixel row code: 1 / sqrt(12) px),
    else (a phase decode that predicts only its columns) the column's. Floored at 1e-3 px so
    that exact coordinates weigh finitely. None for the row without rows.
    """
    floor = np.float32(1e-3)

    def clean(values, fallback):
        v = np.asarray(values, np.float32)
        return np.maximum(np.where(np.isfinite(v), v, fallback), floor)

    q_col = float(maps.stats.get("column_quantum", 0.0) or 0.0)
    if maps.coord_std is not None:
        sig_c = clean(maps.coord_std.ravel()[idx], max(q_col, 1.0) / np.sqrt(12))
        sig_c = np.maximum(sig_c, np.float32(q_col / np.sqrt(12)))
    else:
        sig_c = np.full(len(idx), np.float32(max(q_col, 1.0) / np.sqrt(12)))
    if maps.row is None:
        return sig_c, None
    q_row = float(maps.stats.get("row_quantum", 0.0) or 0.0)
    row_std = getattr(maps, "row_std", None)
    if row_std is not None:
        sig_r = np.maximum(clean(row_std.ravel()[idx], max(q_row, 1.0) / np.sqrt(12)),
                           np.float32(q_row / np.sqrt(12)))
    elif q_row > 0:
        sig_r = np.full(len(idx), np.float32(q_row / np.sqrt(12)))
    else:
        sig_r = sig_c.copy()
    return sig_c, sig_r


def intersect_columns(rig: RigGeometry, rays_cam: np.ndarray, columns: np.ndarray, *, iterations: int = 12):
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
    s, row_at, _ = _solve_columns(rig.projector, rig.t_proj_from_cam, dY, np.asarray(columns, float),
                                  iterations=iterations, tol_px=1e-9)
    return s, row_at


_RAY_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _cached_rays(rig: RigGeometry):
    """Per-pixel camera rays computed once per rig, float32: in the camera frame and in the
    projector frame (three (n,) arrays each). float32 keeps the points within 1e-4 mm."""
    entry = _RAY_CACHE.get(rig)
    if entry is None:
        r = rig.camera.pixel_rays.reshape(-1, 3)
        rp = r @ rig.R_proj_from_cam.T
        f32 = np.float32
        entry = (tuple(np.ascontiguousarray(r[:, i], dtype=f32) for i in range(3)),
                 tuple(np.ascontiguousarray(rp[:, i], dtype=f32) for i in range(3)))
        _RAY_CACHE[rig] = entry
    return entry


def row_disagreement_tolerance(residual, rows, cols, *, floor: float = 1.0, k: float = 4.0):
    """The accepted band of ``decoded row - row where the point projects``, from the data itself.

    A calibration slightly off makes the disagreement drift smoothly over the image, and whole-pixel
    codes add half a pixel of quantisation: an affine fit over the camera image (least squares,
    refit once without the points beyond 3 sigma) takes the drift; its robust spread (1.4826 times
    the median absolute deviation) sets the band, ``k`` spreads wide but at least ``floor`` pixels.

    Parameters
    ----------
    residual : (n,) float
    rows, cols : (n,) int
        Camera pixel of each residual.

    Returns
    -------
    bad : (n,) bool
        Points outside the band.
    band : float
        Its half-width, projector pixels.
    """
    n = len(residual)
    if n < 20:
        return ~(np.abs(residual) <= floor), float(floor)
    A = np.stack([np.ones(n), cols.astype(np.float64), rows.astype(np.float64)], axis=1)
    r = residual.astype(np.float64)
    sel = np.arange(0, n, max(1, n // 50_000))
    keep = sel
    for _ in range(2):
        coef, *_ = np.linalg.lstsq(A[keep], r[keep], rcond=None)
        dev = r[sel] - A[sel] @ coef
        spread = 1.4826 * np.median(np.abs(dev - np.median(dev)))
        keep = sel[np.abs(dev) <= max(3 * spread, floor)]
    band = max(float(floor), k * float(spread))
    return ~(np.abs(r - A @ coef) <= band), band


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


def triangulate(maps: PhaseMaps, rig: RigGeometry, *, method: str = "plane", max_row_error: float | None = None,
                max_ray_gap: float = 1.0, jump_pixels: float = 12.0, min_neighbours: int = 2,
                reject_edges: bool = True, return_map: bool = False):
    """Points from decoded maps.

    Parameters
    ----------
    maps : PhaseMaps
        From :func:`rig.phase_decode.decode_phase` (or the Gray-code and SLMaster decoders); its
        image size must be the camera's. ``coord_std`` and ``row_std`` weigh the two coordinates;
        ``maps.stats["column_quantum"]`` and ``["row_quantum"]`` (projector pixels, 0 when absent)
        say how coarsely each was decoded (1 for whole-pixel Gray code): a quantum's spread
        (``quantum / sqrt(12)``) is the least a coordinate is credited with.
    rig : RigGeometry
        Calibration of the camera and projector.
    method : {"plane", "ray"}
        Column surface (default) or the midpoint of camera and projector rays (needs rows).
    max_row_error : float, optional
        With rows and ``method="plane"``: the largest accepted disagreement (projector pixels)
        between the decoded row and where the point projects, after the drift over the image is
        taken out. Default: from the data (:func:`row_disagreement_tolerance`, at least 1 px).
    max_ray_gap : float
        With ``method="ray"``: largest accepted distance (mm) between the two rays.
    jump_pixels : float
        Neighbours count as support when their depth differs by at most this many pixel footprints
        (``z / f`` mm each) plus four times the predicted spread of their difference (from both
        points' spreads).
    min_neighbours : int
        Fewest supporting 4-neighbours a point needs (0 keeps everything).
    reject_edges : bool
        Also reject points next to a depth step (the less certain of a pair that steps) and flying
        pixels on the border of the decoded region (where its depth steps off the surface inside,
        or the surface is steeper than about 60 degrees): on a silhouette, a shadow border or a
        depth step a real pixel integrates both sides and triangulates between them. Needs
        ``min_neighbours > 0``.
    return_map : bool
        Also return the organised ``(h, w, 3)`` point map (NaN where rejected).

    Returns
    -------
    PointCloud, or (PointCloud, (h, w, 3) float64) with ``return_map``.
        ``stats["rejected"]`` counts the points dropped by each reason; ``stats["rejected_map"]``
        is an ``(h, w)`` int8 map of the reason per pixel (see :data:`REJECTION_CODES`); with
        ``method="plane"``, ``stats["depth"]`` says which axis carried the depth (``carried_by``,
        each axis's share of the depth information ``weights``, the median mm of depth one
        projector pixel of each stands for ``mm_per_px``, the median ``predicted_std_mm``).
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
    reason = np.zeros(h * w, np.int8)
    rays_cam, rays_proj = _cached_rays(rig)
    rays = [c[idx] for c in rays_cam]
    rejected = {}
    depth = None
    if method == "plane":
        cols = maps.column.ravel()[idx].astype(np.float32)
        sig_c, sig_r = _axis_weights(maps, idx)
        rows_dec = None if maps.row is None else maps.row.ravel()[idx].astype(np.float32)
        s, du_ds, dv_ds, off_line = _solve_weighted(
            rig.projector, rig.t_proj_from_cam, tuple(x[idx] for x in rays_proj), cols, rows_dec,
            1 / (sig_c * sig_c), None if sig_r is None else 1 / (sig_r * sig_r))
        ok = np.isfinite(s)
        reason[idx[~ok]] = REJECTION_CODES["no_solution"]
        rejected["no_solution"] = int((~ok).sum())
        # the depth (camera z) each coordinate carries, and the depth's predicted spread
        ray_z = rays[2]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            info_c = np.square(du_ds / sig_c)
            info_r = np.zeros_like(info_c) if sig_r is None else np.square(dv_ds / sig_r)
            sigma_z = ray_z / np.sqrt(info_c + info_r)
            some = np.flatnonzero(ok)
            some = some[:: max(1, some.size // 50_000)]  # medians and shares: a sample is plenty
            depth = _depth_summary(ray_z[some] / np.abs(du_ds[some]),
                                   None if sig_r is None else ray_z[some] / np.abs(dv_ds[some]),
                                   info_c[some].astype(np.float64), info_r[some].astype(np.float64), sigma_z[some])
        if maps.row is not None:
            rr0, cc0 = np.divmod(idx[ok], w)
            resid = off_line[ok]
            if max_row_error is None:
                quant_floor = 1.0 if float(maps.stats.get("row_quantum", 0.0) or 0.0) > 0 else 0.5
                bad_ok, band = row_disagreement_tolerance(resid, rr0, cc0, floor=max(quant_floor, 1.0))
            else:
                bad_ok, band = ~(np.abs(resid) <= max_row_error), float(max_row_error)
            bad_row = np.zeros(len(idx), bool)
            bad_row[np.flatnonzero(ok)[bad_ok]] = True
            rejected["row_disagrees"] = int(bad_row.sum())
            rejected["row_band_px"] = round(band, 3)
            reason[idx[bad_row]] = REJECTION_CODES["row_disagrees"]
            ok &= ~bad_row
        X = [r * s.astype(np.float32) for r in rays]
    else:
        rays64 = np.stack(rays, axis=1).astype(np.float64)
        rays64 /= np.linalg.norm(rays64, axis=1, keepdims=True)
        P, gap, front = _ray_midpoints(rig, rays64, maps.column.ravel()[idx], maps.row.ravel()[idx])
        ok = front & np.isfinite(gap)
        reason[idx[~ok]] = REJECTION_CODES["no_solution"]
        rejected["no_solution"] = int((~ok).sum())
        bad_gap = ok & ~(gap <= max_ray_gap)
        rejected["ray_gap"] = int(bad_gap.sum())
        reason[idx[bad_gap]] = REJECTION_CODES["ray_gap"]
        ok &= ~bad_gap
        X = [P[:, k].astype(np.float32) for k in range(3)]
        sigma_z = np.zeros(len(idx), np.float32)
    if not ok.all():
        idx = idx[ok]
        X = [x[ok] for x in X]
        sigma_z = sigma_z[ok]
    nan = np.full(1, np.nan, np.float32)
    X = [np.concatenate([x, nan]) for x in X]  # the extra entry answers the neighbour index -1
    rr, cc = np.divmod(idx, w)
    grid, origin = _index_grid(rr, cc)
    right, left, down, up = _neighbours(grid, origin, rr, cc)
    keep = np.ones(len(idx), bool)
    if min_neighbours > 0:
        z = X[2]
        zs = z[:-1]
        sig = np.concatenate([np.where(np.isfinite(sigma_z), sigma_z, 0).astype(np.float32), nan])
        foot = np.float32(jump_pixels / cam.K[0, 0]) * zs
        with np.errstate(invalid="ignore"):
            # A pair of neighbours agrees when their depths differ by at most a few footprints plus
            # four times the spread of their difference, from *both* predicted spreads: the verdict
            # on a pair is the same seen from either side.
            nbs = (right, left, down, up)
            var16 = np.float32(16) * sig * sig  # (4 sigma)^2: the pair's band is 4 sqrt(var_i + var_j)
            within = []
            for nb in nbs:
                beyond = np.abs(z[nb] - zs) - foot  # NaN where no neighbour
                within.append((beyond <= 0) | (beyond * beyond <= var16[:-1] + var16[nb]))
            support = sum(a.astype(np.int8) for a in within)
            present = sum((nb >= 0).astype(np.int8) for nb in nbs)
            lonely = support < np.minimum(min_neighbours, np.maximum(present, 1))
            if reject_edges:
                # A pixel next to a depth step integrates both sides and triangulates between them.
                # Of a pair that steps, the less certain one goes: a good sub-pixel point is not lost
                # to a whole-pixel neighbour's wider error. When they are alike, the one with less
                # support among its other neighbours goes (a lone misdecode, not the surface round
                # it), and both when that is alike too (the two sides of a real step).
                ratio = np.float32(STEP_CERTAINTY_RATIO)
                support_nb = np.concatenate([support, np.zeros(1, np.int8)])
                blame = np.zeros(len(zs), bool)
                for nb, a in zip(nbs, within):
                    surer = ratio * sig[:-1] < sig[nb]
                    alike = ~surer & ~(ratio * sig[nb] < sig[:-1])
                    blame |= (nb >= 0) & ~a & ~surer & ~(alike & (support > support_nb[nb]))
                lonely |= blame
        rejected["outliers"] = int(lonely.sum())
        reason[idx[lonely]] = REJECTION_CODES["outliers"]
        flying = np.zeros(len(idx), bool)
        if reject_edges:
            # The edge of the decoded region (a silhouette, a shadow border) is a flying pixel only
            # where its depth steps off the surface its inner neighbours continue; a colour edge
            # (a black square of a board that did not decode) steps in light, not in depth.
            region = np.zeros(h * w, np.uint8)
            region[idx] = 1
            on_border = _region_border(region.reshape(h, w)).ravel()[idx] & ~lonely
            flying = _steps_off_surface(np.flatnonzero(on_border), X, sig, np.float32(1 / cam.K[0, 0]) * zs, grid,
                                        origin, rr, cc, lonely)
            rejected["border_step"] = int(flying.sum())
            reason[idx[flying]] = REJECTION_CODES["border_step"]
        dropped = lonely | flying
        for x in X:
            x[:-1][dropped] = np.nan
        keep &= ~dropped
    normals = _normals(X, right, left, down, up)
    lacking = np.flatnonzero(keep & ~np.isfinite(normals[:, 0]))
    if lacking.size:
        normals[lacking] = _window_normals(lacking, X, grid, origin, rr, cc)
    good = keep & np.isfinite(normals[:, 0])
    rejected["no_normal"] = int((keep & ~good).sum())
    reason[idx[keep & ~good]] = REJECTION_CODES["no_normal"]
    idx, rr, cc = idx[good], rr[good], cc[good]
    points = np.stack([x[:-1][good] for x in X], axis=1).astype(np.float64)
    mean = maps.mean.ravel()[idx]
    top = np.percentile(mean[:: max(1, mean.size // 20000)], 99.5) if mean.size else 1.0
    grey = np.clip(mean / max(float(top), 1e-6), 0, 1).astype(np.float32)
    stats = {"points": int(good.sum()), "decoded_pixels": int(maps.valid.sum()), "rejected": rejected,
             "method": method, "rejected_map": reason.reshape(h, w)}
    if depth is not None:
        stats["depth"] = depth
    cloud = PointCloud(points=points, normals=normals[good].astype(np.float64),
                       colors=np.repeat(grey[:, None], 3, axis=1),
                       pixels=np.stack([rr, cc], axis=1).astype(np.int32),
                       quality=maps.quality.ravel()[idx], stats=stats)
    if return_map:
        full = np.full((h * w, 3), np.nan)
        full[idx] = points
        return cloud, full.reshape(h, w, 3)
    return cloud


#: Of two neighbours whose depths step, the one whose predicted depth spread is this many times the
#: other's is rejected alone; nearer alike, both are.
STEP_CERTAINTY_RATIO = 1.25


def _depth_summary(mm_per_col, mm_per_row, info_c, info_r, sigma_z) -> dict:
    """What carried the depth in a view, for ``scan.json``: each axis's share of the depth
    information (inverse variance), the median depth (mm, camera z) one projector pixel of each
    axis stands for, and the median predicted depth spread."""
    total = info_c + info_r
    fine = np.isfinite(total) & (total > 0)
    share_c = float(np.sum(info_c[fine]) / max(np.sum(total[fine]), 1e-300)) if fine.any() else 1.0

    def med(a):
        a = a[np.isfinite(a)] if a is not None else None
        return None if a is None or not a.size else round(float(np.median(a)), 4)

    if mm_per_row is None:
        carried = "column"
    else:
        carried = "column" if share_c >= 0.9 else "row" if share_c <= 0.1 else "both"
    out = {"carried_by": carried, "weights": {"column": round(share_c, 4)},
           "mm_per_px": {"column": med(mm_per_col)}, "predicted_std_mm": med(sigma_z)}
    if mm_per_row is not None:
        out["weights"]["row"] = round(1.0 - share_c, 4)
        out["mm_per_px"]["row"] = med(mm_per_row)
    return out


def _index_grid(rows, cols):
    """A padded (by 2) grid of point indices (-1 where none) over the points' bounding box, and the
    pixel of its corner."""
    if len(rows) == 0:
        return np.full((5, 5), -1, np.int32), (0, 0)
    r0, c0 = int(rows.min()) - 2, int(cols.min()) - 2
    h, w = int(rows.max()) - r0 + 3, int(cols.max()) - c0 + 3
    grid = np.full((h, w), -1, np.int32)
    grid[rows - r0, cols - c0] = np.arange(len(rows), dtype=np.int32)
    return grid, (r0, c0)


def _neighbours(grid, origin, rows, cols):
    """Indices (into the point list, -1 where none) of the right, left, down and up neighbours of
    points at pixels ``(rows, cols)``."""
    if len(rows) == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty, empty
    gw = grid.shape[1]
    pos = (rows - origin[0]) * gw + (cols - origin[1])
    flat = grid.ravel()
    return flat[pos + 1], flat[pos - 1], flat[pos + gw], flat[pos - gw]


def _window(points, grid, origin, rows, cols, radius=2):
    """Indices (-1 where none) of the points in the ``(2 radius + 1)^2`` window round each point of
    ``points`` (indices into the point list), ``(k, (2 radius + 1)^2)``."""
    gw = grid.shape[1]
    d = np.arange(-radius, radius + 1)
    offsets = (d[:, None] * gw + d[None, :]).ravel()
    pos = (rows[points] - origin[0]) * gw + (cols[points] - origin[1])
    return grid.ravel()[pos[:, None] + offsets[None, :]]


def _steps_off_surface(border, X, sig, foot, grid, origin, rows, cols, dropped):
    """Which ``border`` points (indices) step in depth off the surface their inner neighbours
    continue: along each of the four directions with two surviving points inward, the straight
    continuation ``2 z1 - z2`` predicts the border point's depth within one footprint ``foot``
    (what is left of a smooth surface's curvature) plus four times the spread of that difference,
    and the surface there is no steeper than two footprints a pixel (about 60 degrees from the
    view: steeper, the pixel's footprint spans depths that mix, as on a silhouette). A point with no
    such pair is judged as before: a border.

    Returns
    -------
    flying : (n,) bool
        Over all points, True for the border points that step.
    """
    n = len(X[2]) - 1
    flying = np.zeros(n, bool)
    if not border.size:
        return flying
    gw = grid.shape[1]
    flat = grid.ravel()
    z = X[2]
    pos = (rows[border] - origin[0]) * gw + (cols[border] - origin[1])
    zb, sb, fb = z[border], sig[border], foot[border]
    judged = np.zeros(border.size, bool)
    steps = np.zeros(border.size, bool)
    with np.errstate(invalid="ignore"):
        for off in (1, -1, gw, -gw):
            i1, i2 = flat[pos + off], flat[pos + 2 * off]
            usable = (i1 >= 0) & (i2 >= 0)
            usable[usable] = ~dropped[i1[usable]] & ~dropped[i2[usable]]
            pred = 2 * z[i1] - z[i2]
            spread = np.sqrt(sb * sb + 4 * sig[i1] * sig[i1] + sig[i2] * sig[i2])
            off_surface = ~(np.abs(zb - pred) <= fb + np.float32(4) * spread)
            # steeper than about 60 degrees from the view: the pixel's own footprint spans a depth
            # range that mixes, as on a silhouette
            steep = ~(np.abs(zb - z[i1]) <= 2 * fb + np.float32(4) * np.sqrt(sb * sb + sig[i1] * sig[i1]))
            off_surface |= steep
            judged |= usable
            steps |= usable & off_surface
    flying[border] = steps | ~judged
    return flying


def _window_normals(points, X, grid, origin, rows, cols, radius=2):
    """Normals of ``points`` (indices) from the surviving points of their 5 x 5 window, facing the
    camera; NaN where they do not span a plane (fewer than three, or all in one line of pixels).

    The point map is fitted as an affine function of the pixel offsets, ``X ~ X0 + g_c dc + g_r dr``
    (least squares over the window, closed form per point), and the normal is ``g_c x g_r``: the
    window's own tangents, as the neighbour differences give them where both neighbours exist.
    """
    win = _window(points, grid, origin, rows, cols, radius)
    d = np.arange(-radius, radius + 1, dtype=np.float64)
    dr = np.repeat(d, d.size)[None, :]
    dc = np.tile(d, d.size)[None, :]
    coords = [np.where(win >= 0, c[win], np.nan).astype(np.float64) for c in X]  # (k, 25) each
    have = np.isfinite(coords[2])
    wgt = have.astype(np.float64)
    n = wgt.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        mc, mr = (wgt * dc).sum(axis=1) / n, (wgt * dr).sum(axis=1) / n
        ec, er = (dc - mc[:, None]) * wgt, (dr - mr[:, None]) * wgt
        Ccc, Crr, Ccr = (ec * ec).sum(axis=1), (er * er).sum(axis=1), (ec * er).sum(axis=1)
        det = Ccc * Crr - Ccr * Ccr
        g_c, g_r = [], []
        for x in coords:
            x = np.where(have, x, 0.0)
            Cxc, Cxr = (ec * x).sum(axis=1), (er * x).sum(axis=1)
            g_c.append((Crr * Cxc - Ccr * Cxr) / det)
            g_r.append((Ccc * Cxr - Ccr * Cxc) / det)
        normal = np.stack([g_c[1] * g_r[2] - g_c[2] * g_r[1], g_c[2] * g_r[0] - g_c[0] * g_r[2],
                           g_c[0] * g_r[1] - g_c[1] * g_r[0]], axis=1)
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    own = np.stack([c[points] for c in X], axis=1).astype(np.float64)
    normal = np.where((np.einsum("ij,ij->i", normal, own) > 0)[:, None], -normal, normal)
    normal[~((n >= 3) & (det > 1e-9 * np.maximum(Ccc * Crr, 1e-300)))] = np.nan
    return normal


#: Why a decoded pixel made no point, as ``stats["rejected_map"]`` codes it (0: kept or not decoded).
REJECTION_CODES = {"no_solution": 1, "row_disagrees": 2, "ray_gap": 3, "outliers": 4, "no_normal": 5,
                   "border_step": 6}


def _region_border(region):
    """Pixels of ``region`` (h, w) uint8 with a 4-neighbour outside it (or outside the image),
    after its holes of one or two pixels are filled by a 3 x 3 morphological closing."""
    import cv2

    # replicated borders: the closing must not eat into the image's edge (the erosion below marks it)
    closed = cv2.morphologyEx(region, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    inner = cv2.erode(closed, cross, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return (region > 0) & (inner == 0)
