"""Pinhole devices with OpenCV's lens distortion, and the geometry of the whole rig.

Shared by the scanner (triangulation), the simulator (rendering) and calibration, so that all three
agree on one camera model and one pixel convention.

Pixel convention
----------------
OpenCV's: the centre of the pixel in row ``i`` and column ``j`` of an image is at ``(u, v) = (j, i)``;
the image spans ``[-0.5, w - 0.5] x [-0.5, h - 0.5]``. ``cv2.projectPoints``, ``cv2.calibrateCamera``
and :meth:`PinholeModel.project` all use it. (Open3D's ``create_rays_pinhole`` samples ``u + 0.5``:
it is not used anywhere; :meth:`PinholeModel.pixel_rays` gives the rays of pixel centres instead.)

Frames
------
The camera frame is the rig's reference frame (millimetres, x right, y down, z forward).
``X_proj = R_proj_from_cam @ X_cam + t_proj_from_cam``. The turntable frame has its origin at
``turntable_axis_point_cam``, its z axis along ``turntable_axis_dir_cam`` and, at angle 0, its x axis
along the component of the camera's backward direction ``(0, 0, -1)`` orthogonal to the axis (towards
the camera); see :meth:`RigGeometry.cam_from_turntable`.

Distortion coefficients follow OpenCV's order ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3,
s4]]])``; 4, 5, 8 or 12 of them (the tilted-sensor model with 14 is not supported).
"""
from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field

import numpy as np

from geometry.errors import InputError

PIXEL_CONVENTION = "opencv: pixel (row i, column j) has its centre at (u, v) = (j, i)"

_N_DIST = 12


def _as_dist12(dist) -> np.ndarray:
    d = np.asarray(dist, dtype=float).ravel()
    if d.size not in (0, 4, 5, 8, 12):
        raise InputError(f"distortion needs 4, 5, 8 or 12 coefficients in OpenCV order, got {d.size}",
                         hint="use (k1, k2, p1, p2, k3) or pad with zeros")
    out = np.zeros(_N_DIST)
    out[:d.size] = d
    return out


@dataclass(frozen=True, eq=False)
class PinholeModel:
    """A pinhole camera or projector with OpenCV's distortion model.

    Parameters
    ----------
    K : (3, 3) float
        Intrinsic matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
    dist : (4,), (5,), (8,) or (12,) float
        Distortion coefficients in OpenCV order.
    size : (int, int)
        Image size ``(width, height)`` in pixels.
    """

    K: np.ndarray
    dist: np.ndarray
    size: tuple

    def __post_init__(self):
        K = np.array(self.K, dtype=float)
        if K.shape != (3, 3) or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1 or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError(f"intrinsic matrix must be 3x3 [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
        dist = np.array(np.asarray(self.dist, dtype=float).ravel())
        _as_dist12(dist)
        w, h = (int(self.size[0]), int(self.size[1]))
        if w <= 0 or h <= 0:
            raise InputError(f"image size must be positive (width, height), got {self.size}")
        K.setflags(write=False)
        dist.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "size", (w, h))

    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]

    # -- normalised image plane <-> distorted normalised coordinates ------------------------------
    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Apply the lens distortion to ideal normalised coordinates.

        Parameters
        ----------
        xy : (n, 2) float
            ``(X/Z, Y/Z)`` of points in the device frame.

        Returns
        -------
        xy_d : (n, 2) float
            Distorted normalised coordinates (before the intrinsic matrix).
        """
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = _as_dist12(self.dist)
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        r4 = r2 * r2
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        if k4 or k5 or k6:
            radial = radial / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xy2 = 2 * x * y
        xd = x * radial + p1 * xy2 + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
        yd = y * radial + p1 * (r2 + 2 * y * y) + p2 * xy2 + s3 * r2 + s4 * r4
        return np.stack([xd, yd], axis=1)

    def undistort_normalized(self, xy_d: np.ndarray, iterations: int = 12) -> np.ndarray:
        """Invert :meth:`distort_normalized` by Gauss-Newton (to about 1e-12 for lens-like models).

        Parameters
        ----------
        xy_d : (n, 2) float
            Distorted normalised coordinates.

        Returns
        -------
        xy : (n, 2) float
            Ideal normalised coordinates.
        """
        xy_d = np.asarray(xy_d, dtype=float)
        if not np.any(_as_dist12(self.dist)):
            return xy_d.copy()
        xy = xy_d.copy()
        k = _as_dist12(self.dist)
        analytic = not np.any(k[5:])
        h = 1e-6
        for _ in range(iterations):
            if analytic:
                f, (a, b, c, d) = self._distort5_jacobian(xy, k)
                f = f - xy_d
            else:
                f = self.distort_normalized(xy) - xy_d
                fx = (self.distort_normalized(xy + [h, 0.0]) - xy_d - f) / h
                fy = (self.distort_normalized(xy + [0.0, h]) - xy_d - f) / h
                a, c = fx[:, 0], fx[:, 1]  # Jacobian: a = dxd/dx, b = dxd/dy, c = dyd/dx, d = dyd/dy
                b, d = fy[:, 0], fy[:, 1]
            det = a * d - b * c
            dx = (d * f[:, 0] - b * f[:, 1]) / det
            dy = (-c * f[:, 0] + a * f[:, 1]) / det
            xy[:, 0] -= dx
            xy[:, 1] -= dy
            if np.max(np.abs(dx) + np.abs(dy), initial=0.0) < 1e-13:
                break
        return xy

    @staticmethod
    def _distort5_jacobian(xy, k):
        """Distortion of the 5-term model and its Jacobian ``(dxd/dx, dxd/dy, dyd/dx, dyd/dy)``."""
        k1, k2, p1, p2, k3 = k[:5]
        x, y = xy[:, 0], xy[:, 1]
        xx, yy, xy_ = x * x, y * y, x * y
        r2 = xx + yy
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        rad_r = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d rad / d r^2
        xd = x * rad + 2 * p1 * xy_ + p2 * (r2 + 2 * xx)
        yd = y * rad + p1 * (r2 + 2 * yy) + 2 * p2 * xy_
        cross = 2 * xy_ * rad_r + 2 * p1 * x + 2 * p2 * y
        dxx = rad + 2 * xx * rad_r + 2 * p1 * y + 6 * p2 * x
        dyy = rad + 2 * yy * rad_r + 6 * p1 * y + 2 * p2 * x
        return np.stack([xd, yd], axis=1), (dxx, cross, cross, dyy)

    # -- pixels <-> device frame ------------------------------------------------------------------
    def normalized_to_pixels(self, xy_d: np.ndarray) -> np.ndarray:
        """Distorted normalised coordinates ``(n, 2)`` to pixels ``(n, 2)`` through ``K``."""
        K = self.K
        u = K[0, 0] * xy_d[:, 0] + K[0, 1] * xy_d[:, 1] + K[0, 2]
        v = K[1, 1] * xy_d[:, 1] + K[1, 2]
        return np.stack([u, v], axis=1)

    def pixels_to_normalized(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels ``(n, 2)`` to distorted normalised coordinates ``(n, 2)`` through ``K^-1``."""
        K = self.K
        pixels = np.asarray(pixels, dtype=float)
        y = (pixels[:, 1] - K[1, 2]) / K[1, 1]
        x = (pixels[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        return np.stack([x, y], axis=1)

    def project(self, points_dev: np.ndarray) -> np.ndarray:
        """Project points given in the device frame to pixels (``cv2.projectPoints`` semantics).

        Parameters
        ----------
        points_dev : (n, 3) float
            Points in this device's frame, millimetres. Points with ``Z <= 0`` give NaN.

        Returns
        -------
        pixels : (n, 2) float
            Pixel coordinates, pixel centres at integers.
        """
        P = np.asarray(points_dev, dtype=float).reshape(-1, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(P[:, 2] > 0, P[:, 2], np.nan)
            xy = P[:, :2] / z[:, None]
        return self.normalized_to_pixels(self.distort_normalized(xy))

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """Unit viewing directions, in the device frame, of the given pixels.

        Parameters
        ----------
        pixels : (n, 2) float
            Pixel coordinates (distorted, as seen in the image).

        Returns
        -------
        directions : (n, 3) float
            Unit vectors with positive Z.
        """
        xy = self.undistort_normalized(self.pixels_to_normalized(np.asarray(pixels, dtype=float).reshape(-1, 2)))
        d = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    @functools.cached_property
    def pixel_rays(self) -> np.ndarray:
        """Unit rays of every pixel centre, ``(height, width, 3)`` float, computed once per model."""
        w, h = self.size
        jj, ii = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        rays = self.rays(np.stack([jj.ravel(), ii.ravel()], axis=1)).reshape(h, w, 3)
        rays.setflags(write=False)
        return rays

    def scaled(self, factor: float) -> "PinholeModel":
        """The same lens for an image resized by ``factor`` (pixel centres kept at integers)."""
        K = self.K.copy()
        K[0, 0] *= factor
        K[0, 1] *= factor
        K[1, 1] *= factor
        K[0, 2] = (K[0, 2] + 0.5) * factor - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * factor - 0.5
        w, h = self.size
        return PinholeModel(K, self.dist, (int(round(w * factor)), int(round(h * factor))))

    def to_json(self) -> dict:
        return {"K": self.K.tolist(), "dist": self.dist.tolist(), "size": list(self.size)}

    @classmethod
    def from_json(cls, data: dict) -> "PinholeModel":
        try:
            return cls(np.asarray(data["K"], dtype=float), np.asarray(data["dist"], dtype=float),
                       tuple(data["size"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"device model needs K (3x3), dist and size: {exc}") from None


def _rotation_is_valid(R: np.ndarray) -> bool:
    return R.shape == (3, 3) and np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0


@dataclass(frozen=True, eq=False)
class RigGeometry:
    """Camera, projector and turntable axis, all in the camera frame (millimetres).

    Parameters
    ----------
    camera, projector : PinholeModel
    R_proj_from_cam : (3, 3) float
    t_proj_from_cam : (3,) float
        ``X_proj = R_proj_from_cam @ X_cam + t_proj_from_cam``, millimetres.
    turntable_axis_point_cam : (3,) float or None
        A point of the turntable axis: the origin of the turntable frame (on the table top). None
        (with ``turntable_axis_dir_cam`` None too) for a rig without a turntable, or one whose axis
        was never calibrated: its scans stay in the camera frame.
    turntable_axis_dir_cam : (3,) float or None
        Unit direction of the axis, pointing up out of the table.
    """

    camera: PinholeModel
    projector: PinholeModel
    R_proj_from_cam: np.ndarray
    t_proj_from_cam: np.ndarray
    turntable_axis_point_cam: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 400.0]))
    turntable_axis_dir_cam: np.ndarray = field(default_factory=lambda: np.array([0.0, -1.0, 0.0]))

    def __post_init__(self):
        R = np.array(self.R_proj_from_cam, dtype=float)
        if not _rotation_is_valid(R):
            raise InputError("R_proj_from_cam must be a proper 3x3 rotation matrix")
        t = np.array(self.t_proj_from_cam, dtype=float).reshape(3)
        arrays = [("R_proj_from_cam", R), ("t_proj_from_cam", t)]
        if (self.turntable_axis_point_cam is None) != (self.turntable_axis_dir_cam is None):
            raise InputError("the turntable axis needs both a point and a direction, or neither")
        if self.turntable_axis_point_cam is not None:
            p = np.array(self.turntable_axis_point_cam, dtype=float).reshape(3)
            a = np.array(self.turntable_axis_dir_cam, dtype=float).reshape(3)
            if not np.linalg.norm(a) > 0:
                raise InputError("turntable axis direction must be a non-zero vector")
            arrays += [("turntable_axis_point_cam", p), ("turntable_axis_dir_cam", a / np.linalg.norm(a))]
        for name, arr in arrays:
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def has_turntable(self) -> bool:
        """Whether the rig knows its turntable axis (else scans stay in the camera frame)."""
        return self.turntable_axis_point_cam is not None

    def _require_turntable(self) -> None:
        if not self.has_turntable:
            raise InputError("this rig has no turntable axis",
                             hint="scan one view, or calibrate with board views at several turntable angles")

    @property
    def projector_center_cam(self) -> np.ndarray:
        """The projector's optical centre in the camera frame, ``(3,)`` mm."""
        return -self.R_proj_from_cam.T @ self.t_proj_from_cam

    def cam_to_proj(self, points_cam: np.ndarray) -> np.ndarray:
        """Points ``(n, 3)`` from the camera frame to the projector frame."""
        return np.asarray(points_cam, dtype=float) @ self.R_proj_from_cam.T + self.t_proj_from_cam

    def turntable_basis_cam(self) -> np.ndarray:
        """Columns: the turntable frame's x, y, z axes at angle 0, in the camera frame, ``(3, 3)``."""
        self._require_turntable()
        ez = self.turntable_axis_dir_cam
        back = np.array([0.0, 0.0, -1.0])
        ex = back - ez * (ez @ back)
        if np.linalg.norm(ex) < 1e-9:  # axis along the optical axis: fall back to camera x
            ex = np.array([1.0, 0.0, 0.0]) - ez * ez[0]
        ex /= np.linalg.norm(ex)
        ey = np.cross(ez, ex)
        return np.stack([ex, ey, ez], axis=1)

    def cam_from_turntable(self, angle: float) -> tuple[np.ndarray, np.ndarray]:
        """Pose of the turntable frame turned by ``angle`` radians (right-handed about the axis).

        Returns
        -------
        R : (3, 3) float
        t : (3,) float
            ``X_cam = R @ X_turntable + t``.
        """
        c, s = np.cos(angle), np.sin(angle)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return self.turntable_basis_cam() @ Rz, self.turntable_axis_point_cam.copy()

    def to_json(self) -> dict:
        """A JSON-able dict (millimetres, OpenCV pixel convention)."""
        return {
            "units": "mm",
            "pixel_convention": PIXEL_CONVENTION,
            "camera": self.camera.to_json(),
            "projector": self.projector.to_json(),
            "R_proj_from_cam": self.R_proj_from_cam.tolist(),
            "t_proj_from_cam": self.t_proj_from_cam.tolist(),
            "turntable_axis_point_cam": None if not self.has_turntable else self.turntable_axis_point_cam.tolist(),
            "turntable_axis_dir_cam": None if not self.has_turntable else self.turntable_axis_dir_cam.tolist(),
        }

    @classmethod
    def from_json(cls, data) -> "RigGeometry":
        """Build from :meth:`to_json`'s dict (or its JSON text)."""
        if isinstance(data, (str, bytes)):
            data = json.loads(data)

        def axis(key):
            if data.get(key) is None:
                return None
            return np.asarray(data[key], dtype=float)

        try:
            return cls(
                camera=PinholeModel.from_json(data["camera"]),
                projector=PinholeModel.from_json(data["projector"]),
                R_proj_from_cam=np.asarray(data["R_proj_from_cam"], dtype=float),
                t_proj_from_cam=np.asarray(data["t_proj_from_cam"], dtype=float),
                turntable_axis_point_cam=axis("turntable_axis_point_cam"),
                turntable_axis_dir_cam=axis("turntable_axis_dir_cam"),
            )
        except KeyError as exc:
            raise InputError(f"rig geometry is missing {exc.args[0]!r}",
                             hint="calibrate the rig (rig calibrate) or give a calibration.json") from None
        except (TypeError, ValueError) as exc:
            raise InputError(f"rig geometry is malformed: {exc}") from None

    def scaled(self, camera_factor: float) -> "RigGeometry":
        """The same rig with the camera image resized by ``camera_factor`` (for small test images)."""
        return RigGeometry(self.camera.scaled(camera_factor), self.projector, self.R_proj_from_cam,
                           self.t_proj_from_cam, self.turntable_axis_point_cam, self.turntable_axis_dir_cam)


def look_at(center: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation ``R_dev_from_ref`` of a device at ``center`` looking at ``target`` (its z axis),
    with its -y axis as close to ``up`` as possible. All vectors in the reference frame."""
    z = np.asarray(target, float) - np.asarray(center, float)
    z /= np.linalg.norm(z)
    y = -(np.asarray(up, float) - z * (z @ up))
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=0)


def default_rig() -> RigGeometry:
    """A realistic desktop rig: 1280x1024 camera, 1280x800 projector 180 mm to its right, both
    aimed at an object about 150 mm across whose centre is 400 mm in front of the camera; the
    camera looks 20 degrees down at a vertical turntable axis."""
    camera = PinholeModel(
        K=np.array([[2200.0, 0.0, 643.2], [0.0, 2200.0, 508.7], [0.0, 0.0, 1.0]]),
        dist=np.array([-0.09, 0.14, 4e-4, -3e-4, -0.05]),
        size=(1280, 1024),
    )
    projector = PinholeModel(
        K=np.array([[1750.0, 0.0, 636.5], [0.0, 1750.0, 420.0], [0.0, 0.0, 1.0]]),
        dist=np.array([0.035, -0.02, 2e-4, 1e-4, 0.0]),
        size=(1280, 800),
    )
    pitch = np.radians(20.0)
    up_cam = np.array([0.0, -np.cos(pitch), -np.sin(pitch)])  # world up seen from the tilted camera
    object_centre = np.array([0.0, 0.0, 400.0])
    proj_centre = np.array([180.0, -10.0, 15.0])
    R = look_at(proj_centre, object_centre, up_cam)
    t = -R @ proj_centre
    return RigGeometry(camera, projector, R, t,
                       turntable_axis_point_cam=object_centre - 60.0 * up_cam,
                       turntable_axis_dir_cam=up_cam)
