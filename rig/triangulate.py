"""Triangulate decoded projector coordinates into points, in millimetres, in the camera frame.

With columns only, each camera pixel's ray is intersected with the surface of projector points whose
*distorted* column is the decoded one: a plane when the projector has no distortion, slightly curved
otherwise. The camera ray's image in the projector is a straight line of its normalised image plane
(the epipolar line, from the epipole towards the ray's vanishing point), so the intersection is a 1-D
root of "distorted column along that line = decoded column", found by Newton's method in the
normalised coordinate ``x``. Unlike a search in depth along the ray, that is equally well posed at
100 mm and at several metres, for any baseline (the column's slope in ``x`` is about the focal length
whatever the depth); three iterations reach 1e-4 px. The depth then follows in closed form. When rows
are decoded too, the point is still found from the column (the row direction is nearly parallel to
the epipolar lines and carries little depth), and the row is used to reject points whose decoded row
disagrees with where the point projects (``method="plane"``); ``method="ray"`` takes the midpoint of
the camera and projector rays instead.

Outliers rejected: solutions behind a device or that do not converge; points whose decoded row
disagrees with the bulk by more than the data's own spread (a robust fit of the disagreement over
the image, so that a calibration slightly off moves the bulk, not the verdict); points with too few
neighbours at a similar depth; and points next to a depth step or on the border of the decoded
region (flying pixels: a pixel straddling a silhouette, a shadow border or a step mixes both sides).
"A similar depth" is set by the data: a few pixel footprints plus three times the depth that the
decoded column's own uncertainty or quantisation stands for at that point, so that whole-pixel Gray
code, whose depth is a staircase of one column per step (10 mm a step at 3.6 m), keeps its treads.
Holes of a pixel or two inside the decoded region (a single failed decode) are not borders.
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
    derivatives ``du/dx`` and ``du/dy``, and the distorted row. Analytic for the 5-term model (k1,
    k2, p1, p2, k3); others by finite differences. Constants are Python floats so that float32
    input stays float32 (NumPy 2 promotion rules)."""
    K = [[float(v) for v in row] for row in proj.K]
    k = [0.0] * 12
    k[:proj.dist.size] = [float(v) for v in proj.dist]
    if any(k[5:]):
        h = 1e-6

        def uv(xx, yy):
            d = proj.distort_normalized(np.stack([xx, yy], 1).astype(np.float64))
            return K[0][0] * d[:, 0] + K[0][1] * d[:, 1] + K[0][2], K[1][1] * d[:, 1] + K[1][2]

        u, v = uv(x, y)
        ux = (uv(x + h, y)[0] - u) / h
        uy = (uv(x, y + h)[0] - u) / h
        return u.astype(x.dtype), ux.astype(x.dtype), uy.astype(x.dtype), v.astype(x.dtype)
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
    u = K[0][0] * xd + K[0][1] * yd + K[0][2]
    return u, K[0][0] * xd_x + K[0][1] * cross, K[0][0] * cross + K[0][1] * yd_y, K[1][1] * yd + K[1][2]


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


def triangulate(maps: PhaseMaps, rig: RigGeometry, *, method: str = "plane", max_row_error: float | None = None,
                max_ray_gap: float = 1.0, jump_pixels: float = 12.0, min_neighbours: int = 2,
                reject_edges: bool = True, return_map: bool = False):
    """Points from decoded maps.

    Parameters
    ----------
    maps : PhaseMaps
        From :func:`rig.phase_decode.decode_phase` (or the Gray-code and SLMaster decoders); its
        image size must be the camera's. ``maps.stats["column_quantum"]`` (projector pixels, 0 when
        absent) says how coarsely the columns were decoded (1 for whole-pixel Gray code).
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
        (``z / f`` mm each) plus three times the depth the column's uncertainty stands for.
    min_neighbours : int
        Fewest supporting 4-neighbours a point needs (0 keeps everything).
    reject_edges : bool
        Also reject points next to a depth step or on the border of the decoded region: on a
        silhouette, a shadow border or a depth step a real pixel integrates both sides and
        triangulates between them (a "flying pixel"). Costs a one-pixel band along the borders of
        the decoded region; holes of one or two pixels inside it do not count. Needs
        ``min_neighbours > 0``.
    return_map : bool
        Also return the organised ``(h, w, 3)`` point map (NaN where rejected).

    Returns
    -------
    PointCloud, or (PointCloud, (h, w, 3) float64) with ``return_map``.
        ``stats["rejected"]`` counts the points dropped by each reason; ``stats["rejected_map"]``
        is an ``(h, w)`` int8 map of the reason per pixel (see :data:`REJECTION_CODES`).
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
    quantum = float(maps.stats.get("column_quantum", 0.0) or 0.0)
    if method == "plane":
        cols = maps.column.ravel()[idx].astype(np.float32)
        s, row_at, du_ds = _solve_columns(rig.projector, rig.t_proj_from_cam, tuple(x[idx] for x in rays_proj), cols)
        ok = np.isfinite(s)
        reason[idx[~ok]] = REJECTION_CODES["no_solution"]
        rejected["no_solution"] = int((~ok).sum())
        if maps.row is not None:
            rr0, cc0 = np.divmod(idx[ok], w)
            resid = row_at[ok] - maps.row.ravel()[idx[ok]]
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
        # the depth along the camera's z that one projector column stands for here
        dz_du = np.abs(rays[2] / du_ds).astype(np.float32)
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
        dz_du = np.zeros(len(idx), np.float32)
    if not ok.all():
        idx = idx[ok]
        X = [x[ok] for x in X]
        dz_du = dz_du[ok]
    nan = np.full(1, np.nan, np.float32)
    X = [np.concatenate([x, nan]) for x in X]  # the extra entry answers the neighbour index -1
    rr, cc = np.divmod(idx, w)
    right, left, down, up = _neighbours(rr, cc)
    keep = np.ones(len(idx), bool)
    if min_neighbours > 0:
        z = X[2]
        zs = z[:-1]
        sigma_u = np.maximum(maps.coord_std.ravel()[idx], np.float32(0)) if maps.coord_std is not None else 0
        sigma_u = np.where(np.isfinite(sigma_u), sigma_u, 0).astype(np.float32)
        # one quantum of a whole-pixel code is a full step between neighbours: allow one and a half
        step = np.maximum(np.float32(3 * np.sqrt(2)) * sigma_u, np.float32(1.5 * quantum)) * dz_du
        tol = np.float32(jump_pixels / cam.K[0, 0]) * zs + step
        with np.errstate(invalid="ignore"):
            gaps = [np.abs(z[nb] - zs) for nb in (right, left, down, up)]  # NaN where no neighbour
            support = sum((g <= tol).astype(np.int8) for g in gaps)
            present = sum((nb >= 0).astype(np.int8) for nb in (right, left, down, up))
            lonely = support < np.minimum(min_neighbours, np.maximum(present, 1))
            if reject_edges:
                # A pixel next to a depth step, or on the edge of the decoded region (silhouette,
                # shadow border), integrates two different things and triangulates between them.
                # Holes of a pixel or two inside the region (one failed decode) are no edge.
                steps = sum(((nb >= 0) & ~(g <= tol)).astype(np.int8) for nb, g in
                            zip((right, left, down, up), gaps))
                region = np.zeros(h * w, np.uint8)
                region[idx] = 1
                on_border = _region_border(region.reshape(h, w)).ravel()[idx]
                lonely |= (steps > 0) | on_border
        rejected["outliers"] = int(lonely.sum())
        reason[idx[lonely]] = REJECTION_CODES["outliers"]
        for x in X:
            x[:-1][lonely] = np.nan
        keep &= ~lonely
    normals = _normals(X, right, left, down, up)
    good = keep & np.isfinite(normals[:, 0])
    rejected["no_normal"] = int((keep & ~good).sum())
    reason[idx[keep & ~good]] = REJECTION_CODES["no_normal"]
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
                              "method": method, "rejected_map": reason.reshape(h, w)})
    if return_map:
        full = np.full((h * w, 3), np.nan)
        full[idx] = points
        return cloud, full.reshape(h, w, 3)
    return cloud


#: Why a decoded pixel made no point, as ``stats["rejected_map"]`` codes it (0: kept or not decoded).
REJECTION_CODES = {"no_solution": 1, "row_disagrees": 2, "ray_gap": 3, "outliers": 4, "no_normal": 5}


def _region_border(region):
    """Pixels of ``region`` (h, w) uint8 with a 4-neighbour outside it (or outside the image),
    after its holes of one or two pixels are filled by a 3 x 3 morphological closing."""
    import cv2

    # replicated borders: the closing must not eat into the image's edge (the erosion below marks it)
    closed = cv2.morphologyEx(region, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    inner = cv2.erode(closed, cross, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return (region > 0) & (inner == 0)
