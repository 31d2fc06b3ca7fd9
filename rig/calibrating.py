"""Calibrate the camera, the projector and the turntable from board captures.

The method (Moreno and Taubin, "Simple, accurate, and robust projector-camera calibration", 3DIMPVT
2012), made robust where the reference implementation is weak:

1. Each board pose is captured under the structured-light sequence. The board's corners are found
   in the camera image (white frame, or the mean of a phase sequence) and refined to sub-pixel
   accuracy (:mod:`rig.board`).
2. The sequence is decoded to projector (column, row) per camera pixel (:mod:`rig.graycode`, or
   :mod:`rig.phase_decode`). Around each corner a *local homography* from camera to projector
   pixels is fitted to the decoded pixels of a window (RANSAC, then least squares on the inliers)
   and the corner is carried through it: the projector sees the board's corners as if it were a
   camera. Where a window has too few decoded pixels it is enlarged once; corners that still lack
   support are reported (not silently dropped), and so are poses left with too few corners.
3. Camera and projector intrinsics come from ``cv2.calibrateCamera`` (corners whose residual is far
   above the noise are rejected and the calibration repeated); ``cv2.stereoCalibrate`` with fixed
   intrinsics gives a first projector pose.
4. One bundle adjustment refines everything at once: both devices' intrinsics and distortion, the
   projector pose, the free board poses and, for the views taken at several turntable angles, the
   turntable axis (direction and a point), the board's pose on the table and the angles. Outliers
   above four times the robust noise level are removed and the adjustment repeated.

The turntable's angle direction: the axis direction is chosen so that a positive commanded angle
turns the table right-handedly about it (the convention of :class:`RigGeometry`); without commanded
angles, so that the angles grow in the order the views are given. The axis point is put on the table
top, assuming the board stood on the table with the outer edge of its margin (:attr:`Board.plate`).

RMS figures are Euclidean per point, in pixels, as OpenCV reports them: ``camera_rms`` and
``projector_rms`` from each device's own calibration, ``stereo_rms`` over both devices' corners in the
joint adjustment (``cv2.stereoCalibrate``'s definition).
"""
from __future__ import annotations

import dataclasses
import glob as _glob
import json
import logging
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares

from geometry.errors import InputError

from .board import Board, BoardDetection, detect_board
from .calibration import calibration_document, save_calibration
from .camera_model import PinholeModel, RigGeometry
from .graycode import GrayCodeLayout, decode_graycode

log = logging.getLogger(__name__)

SEQUENCES = ("opencv-graycode", "phase")
IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg", ".pgm", ".ppm")

#: Fewest corners with projector coordinates for a pose to take part in the projector calibration.
MIN_POSE_CORNERS = 6
#: Fewest usable poses for a calibration.
MIN_POSES = 3


# ------------------------------------------------------------------------------------------------
# Observations
# ------------------------------------------------------------------------------------------------
@dataclass(eq=False)
class PoseObservation:
    """What one board pose contributes.

    Attributes
    ----------
    name : str
        The capture folder (or the simulated pose's name).
    ids : (n,) int
        Corner ids seen by the camera.
    object_points : (n, 3) float
        Their board coordinates, mm.
    cam_corners : (n, 2) float
        Camera pixels.
    proj_corners : (n, 2) float
        Projector pixels by local homography, NaN where the corner had too little support.
    support : (n,) int
        Decoded pixels that supported each corner's homography (inliers).
    fit_rms : (n,) float
        RMS of each local homography over its inliers, projector pixels.
    group : int or None
        Turntable group (views of one board placement at several angles), None for a free pose.
    angle : float or None
        Commanded turntable angle in radians, when known.
    skipped : list of str
        Why corners lack projector coordinates.
    """

    name: str
    ids: np.ndarray
    object_points: np.ndarray
    cam_corners: np.ndarray
    proj_corners: np.ndarray
    support: np.ndarray
    fit_rms: np.ndarray
    group: int | None = None
    angle: float | None = None
    skipped: list = field(default_factory=list)

    @property
    def proj_ok(self) -> np.ndarray:
        return np.isfinite(self.proj_corners).all(axis=1)


def local_homography_corners(cam_corners, column, row, valid, *, half_window: int, min_points: int,
                             discrete: bool, ransac_threshold: float | None = None):
    """Projector coordinates of camera corners by local homographies (Moreno-Taubin).

    Parameters
    ----------
    cam_corners : (n, 2) float
        Corner positions in the camera image.
    column, row : (h, w) array
        Decoded projector column and row of every camera pixel.
    valid : (h, w) bool
        Where the decoding is valid.
    half_window : int
        The window around each corner spans ``2 half_window + 1`` pixels each way.
    min_points : int
        Fewest valid pixels a window needs; a window with fewer is enlarged once by 1.5.
    discrete : bool
        Whether the decoded coordinates are integers (Gray code): sets the RANSAC threshold.
    ransac_threshold : float, optional
        Inlier threshold in projector pixels (default 1.0 for integer codes, 0.5 otherwise).

    Returns
    -------
    proj : (n, 2) float
        NaN where a corner could not be carried over.
    support : (n,) int
    fit_rms : (n,) float
    reasons : list of str or None
        Why each corner failed (None where it did not).
    """
    cam_corners = np.asarray(cam_corners, float).reshape(-1, 2)
    h, w = valid.shape
    thr = ransac_threshold if ransac_threshold is not None else (1.0 if discrete else 0.5)
    n = len(cam_corners)
    proj = np.full((n, 2), np.nan)
    support = np.zeros(n, np.int64)
    fit_rms = np.full(n, np.nan)
    reasons: list = [None] * n
    for k, (cx, cy) in enumerate(cam_corners):
        result = None
        for half in (half_window, int(round(1.5 * half_window))):
            x0, x1 = int(round(cx)) - half, int(round(cx)) + half + 1
            y0, y1 = int(round(cy)) - half, int(round(cy)) + half + 1
            if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
                reasons[k] = "window leaves the image"
                break
            ok = valid[y0:y1, x0:x1]
            count = int(ok.sum())
            if count < min_points:
                reasons[k] = f"{count} decoded pixels in its {2 * half + 1}x{2 * half + 1} window (needs {min_points})"
                continue
            yy, xx = np.nonzero(ok)
            src = np.stack([xx + x0, yy + y0], axis=1).astype(np.float64)
            dst = np.stack([column[y0:y1, x0:x1][ok], row[y0:y1, x0:x1][ok]], axis=1).astype(np.float64)
            # Centre on the corner: better conditioning, and the corner maps through H at the origin.
            src_c = src - (cx, cy)
            # Least squares, trimmed twice, first: when what remains agrees with it to the threshold
            # and it kept nearly every pixel, RANSAC would find the same inliers, only slower.
            inl = np.ones(len(src), bool)
            for _ in range(3):
                H = cv2.findHomography(src_c[inl], dst[inl], 0)[0] if inl.sum() >= 4 else None
                if H is None:
                    inl = None
                    break
                r = np.abs(cv2.perspectiveTransform(src_c.reshape(-1, 1, 2), H).reshape(-1, 2) - dst).max(axis=1)
                new_inl = r <= thr
                if np.array_equal(new_inl, inl):
                    break
                inl = new_inl
            if inl is not None and not (np.array_equal(r <= thr, inl) and inl.mean() >= 0.9):
                inl = None
            if inl is None:
                H, mask = cv2.findHomography(src_c, dst, cv2.RANSAC, thr, maxIters=500, confidence=0.999)
                if H is None:
                    reasons[k] = "no homography fits the decoded pixels around it"
                    continue
                inl = mask.ravel().astype(bool)
            if inl.sum() < min_points:
                reasons[k] = f"only {int(inl.sum())} of {count} decoded pixels agree on a homography"
                continue
            H2, _ = cv2.findHomography(src_c[inl], dst[inl], 0)
            if H2 is not None:
                H = H2
            mapped = cv2.perspectiveTransform(src_c[inl].reshape(-1, 1, 2), H).reshape(-1, 2)
            rms = float(np.sqrt(np.mean(np.sum((mapped - dst[inl]) ** 2, axis=1))))
            p = H @ np.array([0.0, 0.0, 1.0])
            result = (p[:2] / p[2], int(inl.sum()), rms)
            break
        if result is not None:
            proj[k], support[k], fit_rms[k] = result
            reasons[k] = None
    return proj, support, fit_rms, reasons


def default_half_window(camera_width: int, spacing: float) -> int:
    """Window half-size around a corner: a quarter of a square, at least the reference's
    ``ceil(width / 180)``, at most 40 pixels."""
    base = int(math.ceil(camera_width / 180.0))
    if not np.isfinite(spacing):
        return base
    return int(np.clip(round(0.25 * spacing), base, 40))


def observe_pose(name: str, texture, column, row, valid, board: Board, *, discrete: bool,
                 group=None, angle=None, min_points: int | None = None,
                 detection: BoardDetection | None = None) -> PoseObservation | None:
    """Detect the board and carry its corners to the projector for one pose.

    Parameters
    ----------
    texture : (h, w) array
        The image the board is detected in (white frame, or the mean of a phase sequence).
    column, row, valid : (h, w) arrays
        Decoded projector coordinates.
    detection : BoardDetection, optional
        Corners already found (skips detection).

    Returns
    -------
    PoseObservation, or None when the board is not found.
    """
    det = detection if detection is not None else detect_board(texture, board)
    if det is None:
        return None
    h, w = valid.shape
    half = default_half_window(w, det.spacing)
    if min_points is None:
        # A quarter of the window: two of the four squares around a corner are black and may not
        # decode at all, and the window may touch the board's edge.
        min_points = max(16, (2 * half + 1) ** 2 // 4)
    proj, support, fit_rms, reasons = local_homography_corners(
        det.corners, column, row, valid, half_window=half, min_points=min_points, discrete=discrete)
    skipped = [f"corner {int(i)} at ({c[0]:.0f}, {c[1]:.0f}): {r}"
               for i, c, r in zip(det.ids, det.corners, reasons) if r is not None]
    return PoseObservation(name=name, ids=det.ids, object_points=det.object_points, cam_corners=det.corners,
                           proj_corners=proj, support=support, fit_rms=fit_rms, group=group, angle=angle,
                           skipped=skipped)


# ------------------------------------------------------------------------------------------------
# Capture folders
# ------------------------------------------------------------------------------------------------
def list_capture_images(folder) -> list:
    """The images of one capture folder, sorted by name (numbers in names compared as numbers)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("capture folder not found", path=folder)
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")]
    # Natural order, so that img_2 comes before img_10; zero-padded names sort the same either way.
    return sorted(files, key=lambda p: [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)])


def read_capture(folder, n_expected: int, what: str) -> np.ndarray:
    """Read one capture folder as an ``(n, h, w)`` stack of grey images (8 or 16 bits).

    Raises
    ------
    InputError
        Wrong image count for the sequence, unreadable images, or images of different sizes.
    """
    folder = Path(folder)
    files = list_capture_images(folder)
    if len(files) != n_expected:
        raise InputError(f"{len(files)} images, but the {what} has {n_expected}", path=folder,
                         hint="each capture folder holds one board pose's images in sequence order"
                              " (sorted by name)")
    # PNG decoding releases the GIL: two threads read twice as fast on this 2-core machine.
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=2) as pool:
        decoded = list(pool.map(lambda f: cv2.imread(str(f), cv2.IMREAD_UNCHANGED), files))
    images = []
    for f, img in zip(files, decoded):
        if img is None:
            raise InputError("cannot read this image", path=f, hint="is it a complete PNG/TIFF/BMP/JPEG file?")
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
        if images and img.shape != images[0].shape:
            raise InputError(f"image is {img.shape[1]}x{img.shape[0]} but {files[0].name} is "
                             f"{images[0].shape[1]}x{images[0].shape[0]}", path=f,
                             hint="every image of a capture must have the same size")
        if images and img.dtype != images[0].dtype:
            raise InputError(f"image has {img.dtype} pixels but {files[0].name} has {images[0].dtype}", path=f)
        images.append(img)
    return np.stack(images)


@dataclass(frozen=True)
class SequenceSpec:
    """How the captures were taken: the sequence kind and its decoding settings."""

    kind: str
    projector_size: tuple
    white_threshold: float = 5.0
    black_threshold: float = 10.0
    phase: object = None  # rig.patterns.PhaseShiftSequence for kind "phase"

    @property
    def n_images(self) -> int:
        if self.kind == "opencv-graycode":
            return GrayCodeLayout(*self.projector_size).n_images
        return self.phase.count

    @property
    def description(self) -> str:
        if self.kind == "opencv-graycode":
            lay = GrayCodeLayout(*self.projector_size)
            return (f"OpenCV Gray code for {self.projector_size[0]}x{self.projector_size[1]}: "
                    f"{lay.n_patterns} patterns (pattern and inverse per bit, columns then rows), white, black")
        return f"phase shifting ({self.phase.describe()})"


def phase_sequence_for(projector_size, folder=None):
    """The phase sequence of a capture: ``sequence.json`` in the folder if present, else the default
    4-step sequence with columns and rows."""
    from .patterns import PhaseShiftSequence, default_periods

    if folder is not None:
        spec = Path(folder) / "sequence.json"
        if spec.exists():
            try:
                seq = PhaseShiftSequence.from_json(json.loads(spec.read_text()))
            except (ValueError, KeyError, TypeError) as exc:
                raise InputError(f"cannot read the phase sequence: {exc}", path=spec) from None
            if not seq.row_periods:
                raise InputError("the phase sequence has no row patterns: the projector calibration needs both",
                                 path=spec, hint="capture columns and rows")
            return seq
    w, h = (int(v) for v in projector_size)
    return PhaseShiftSequence((w, h), 4, default_periods(w), default_periods(h, finest=16.0))


def decode_stack(stack: np.ndarray, spec: SequenceSpec):
    """Decode one capture: ``(texture, column, row, valid, discrete)``."""
    if spec.kind == "opencv-graycode":
        lay = GrayCodeLayout(*spec.projector_size)
        # Thresholds are given in 8-bit grey levels; 12- and 16-bit images get them scaled.
        scale = 1.0
        if stack.dtype == np.uint16:
            scale = (4095.0 if int(stack[lay.white_index].max()) <= 4095 else 65535.0) / 255.0
        maps = decode_graycode(stack, spec.projector_size, white_threshold=spec.white_threshold * scale,
                               black_threshold=spec.black_threshold * scale)
        return stack[lay.white_index], maps.column, maps.row, maps.valid, True
    from .phase_decode import decode_phase

    maps = decode_phase(stack, spec.phase)
    return maps.mean, maps.column, maps.row, maps.valid, False


# ------------------------------------------------------------------------------------------------
# Projection model for the adjustment (OpenCV's, 5 coefficients)
# ------------------------------------------------------------------------------------------------
def _project(intr, P):
    """Pixels of camera-frame points ``P (n, 3)``; ``intr = (fx, fy, cx, cy, k1, k2, p1, p2, k3)``."""
    fx, fy, cx, cy, k1, k2, p1, p2, k3 = intr
    x = P[:, 0] / P[:, 2]
    y = P[:, 1] / P[:, 2]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([fx * xd + cx, fy * yd + cy], axis=1)


def _rodrigues(rvec):
    return cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))[0]


def _rot_axis(axis, angle):
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


def _intr_vector(K, dist):
    d = np.zeros(5)
    dist = np.asarray(dist, float).ravel()
    d[:min(5, dist.size)] = dist[:5]
    return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d])


def _intr_to_model(v, size):
    K = np.array([[v[0], 0, v[2]], [0, v[1], v[3]], [0, 0, 1.0]])
    return PinholeModel(K, np.asarray(v[4:9], float), size)


def _orthonormal_basis(a):
    a = a / np.linalg.norm(a)
    helper = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    return e1, e2


class _Adjustment:
    """Joint bundle adjustment of both devices, the projector pose, board poses and the turntable."""

    def __init__(self, poses, cam_intr, proj_intr, R_pc, t_pc, board_poses, axis=None, proj_k3=False):
        self.poses = poses
        self.proj_k3 = proj_k3
        self.groups = sorted({p.group for p in poses if p.group is not None})
        self.free = [i for i, p in enumerate(poses) if p.group is None]
        # Masks of points used (outlier rejection flips them off).
        self.use_cam = [np.ones(len(p.ids), bool) for p in poses]
        self.use_proj = [p.proj_ok.copy() for p in poses]
        x = [np.asarray(cam_intr, float), np.asarray(proj_intr if proj_k3 else proj_intr[:8], float),
             cv2.Rodrigues(R_pc)[0].ravel(), np.asarray(t_pc, float)]
        for i in self.free:
            R, t = board_poses[i]
            x += [cv2.Rodrigues(R)[0].ravel(), np.asarray(t, float)]
        if self.groups:
            a0, p0, group_ref, angles = axis  # initial axis, point, per-group reference pose, per-pose angle
            self.a0 = a0 / np.linalg.norm(a0)
            self.e1, self.e2 = _orthonormal_basis(self.a0)
            self.p0 = np.asarray(p0, float)
            x.append(np.zeros(4))  # axis tilt (2) and point shift (2)
            self.first_of_group = {}
            for g in self.groups:
                members = [i for i, p in enumerate(poses) if p.group == g]
                self.first_of_group[g] = members[0]
                R, t = group_ref[g]
                x += [cv2.Rodrigues(R)[0].ravel(), np.asarray(t, float)]
            self.angle_index = [i for i, p in enumerate(poses) if p.group is not None and
                                i != self.first_of_group[p.group]]
            x.append(np.array([angles.get(i, 0.0) for i in self.angle_index], float))
        self.x0 = np.concatenate(x)

    def unpack(self, x):
        out = {}
        k = 0
        out["cam"] = x[k:k + 9]; k += 9
        n_p = 9 if self.proj_k3 else 8
        out["proj"] = np.concatenate([x[k:k + n_p], np.zeros(9 - n_p)]); k += n_p
        out["R_pc"] = _rodrigues(x[k:k + 3]); out["t_pc"] = x[k + 3:k + 6]; k += 6
        poses = [None] * len(self.poses)
        for i in self.free:
            poses[i] = (_rodrigues(x[k:k + 3]), x[k + 3:k + 6]); k += 6
        if self.groups:
            tilt = x[k:k + 4]; k += 4
            a = self.a0 + tilt[0] * self.e1 + tilt[1] * self.e2
            a /= np.linalg.norm(a)
            p = self.p0 + tilt[2] * self.e1 + tilt[3] * self.e2
            out["axis_dir"], out["axis_point"] = a, p
            ref = {}
            for g in self.groups:
                ref[g] = (_rodrigues(x[k:k + 3]), x[k + 3:k + 6]); k += 6
            angles = np.zeros(len(self.poses))
            angles[self.angle_index] = x[k:k + len(self.angle_index)]; k += len(self.angle_index)
            out["angles"] = angles
            out["group_ref"] = ref
            for i, pose in enumerate(self.poses):
                if pose.group is None:
                    continue
                Rg, tg = ref[pose.group]
                Ra = _rot_axis(a, angles[i])
                poses[i] = (Ra @ Rg, Ra @ (tg - p) + p)
        out["poses"] = poses
        return out

    def residuals(self, x, split=False):
        u = self.unpack(x)
        res_c, res_p = [], []
        for i, pose in enumerate(self.poses):
            R, t = u["poses"][i]
            X = pose.object_points @ R.T + t
            mc = self.use_cam[i]
            res_c.append((_project(u["cam"], X[mc]) - pose.cam_corners[mc]))
            mp = self.use_proj[i]
            Xp = X[mp] @ u["R_pc"].T + u["t_pc"]
            res_p.append((_project(u["proj"], Xp) - pose.proj_corners[mp]))
        if split:
            return res_c, res_p
        return np.concatenate([r.ravel() for r in res_c + res_p])

    def solve(self, x0=None):
        x0 = self.x0 if x0 is None else x0
        # Levenberg-Marquardt (MINPACK, QR-based): a few hundred parameters at most, and no SVD per
        # iteration, which the trust-region solver would need.
        sol = least_squares(self.residuals, x0, method="lm", x_scale="jac", ftol=1e-12, xtol=1e-12,
                            gtol=1e-12, max_nfev=100 * (len(x0) + 1))
        return sol.x

    def point_errors(self, x):
        res_c, res_p = self.residuals(x, split=True)
        return [np.linalg.norm(r, axis=1) for r in res_c], [np.linalg.norm(r, axis=1) for r in res_p]


def _robust_sigma(errors: np.ndarray) -> float:
    """Per-axis noise from Euclidean 2-D errors: the median of a Rayleigh variable is 1.1774 sigma."""
    return float(np.median(errors) / 1.1774) if errors.size else 0.0


def _calibrate_device(obj_list, img_list, size, flags, what: str):
    """``cv2.calibrateCamera`` with one round of outlier rejection. Returns (rms, K, dist, rvecs,
    tvecs, keep masks, n_rejected)."""
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    keep = [np.ones(len(o), bool) for o in obj_list]
    rejected = 0
    for attempt in range(3):
        objs = [o[k].astype(np.float32) for o, k in zip(obj_list, keep)]
        imgs = [i[k].astype(np.float32).reshape(-1, 1, 2) for i, k in zip(img_list, keep)]
        # on one thread: OpenCV's parallel sums inside the solver add up in a different order
        # from run to run, and the same captures then gave intrinsics differing in the 7th digit
        threads = cv2.getNumThreads()
        cv2.setNumThreads(1)
        try:
            rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(objs, imgs, tuple(int(v) for v in size), None, None,
                                                              flags=flags, criteria=criteria)
        except cv2.error as exc:
            raise InputError(f"the {what} calibration failed in OpenCV: {exc.err}",
                             hint="check that the board is seen at several different tilts") from None
        finally:
            cv2.setNumThreads(threads)
        errs = []
        for o, i, k, rv, tv in zip(obj_list, img_list, keep, rvecs, tvecs):
            proj, _ = cv2.projectPoints(o.astype(np.float64), rv, tv, K, dist)
            errs.append(np.linalg.norm(proj.reshape(-1, 2) - i, axis=1))
        all_err = np.concatenate([e[k] for e, k in zip(errs, keep)])
        limit = max(4.0 * _robust_sigma(all_err), 0.25)
        new_keep = [k & (e <= limit) for e, k in zip(errs, keep)]
        newly = sum(int(k.sum() - nk.sum()) for k, nk in zip(keep, new_keep))
        if newly == 0 or attempt == 2:
            break
        keep = new_keep
        rejected += newly
    return float(rms), K, dist.ravel(), rvecs, tvecs, keep, rejected


def _average_rotation(Rs):
    M = np.sum(Rs, axis=0)
    U, _, Vt = np.linalg.svd(M)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return R


def _init_axis(poses, board_poses, groups):
    """First axis estimate from the board poses of each turntable group, and the angles."""
    axes, angle_guess = [], {}
    A_rows, b_rows = [], []
    ref = {}
    for g in groups:
        members = [i for i, p in enumerate(poses) if p.group == g]
        i0 = members[0]
        R0, t0 = board_poses[i0]
        ref[g] = (R0, t0)
        for i in members[1:]:
            R, t = board_poses[i]
            R_rel = R @ R0.T
            rv = cv2.Rodrigues(R_rel)[0].ravel()
            ang = np.linalg.norm(rv)
            if ang < 1e-6:
                continue
            axes.append((rv / ang, ang, i, i0))
            A_rows.append(np.eye(3) - R_rel)
            b_rows.append(t - R_rel @ t0)
    if not axes:
        raise InputError("the turntable views do not turn: every view shows the board at the same angle",
                         hint="capture the board at several turntable angles (e.g. -40 to 40 degrees)")
    # Sign: commanded angles when known, else the order of the views.
    ref_dir = axes[0][0]
    votes = 0.0
    for d, ang, i, i0 in axes:
        s = 1.0 if d @ ref_dir >= 0 else -1.0
        ca, c0 = poses[i].angle, poses[i0].angle
        if ca is not None and c0 is not None:
            votes += s * np.sign(ca - c0)
        else:
            votes += s * np.sign(i - i0)
    if votes < 0:
        ref_dir = -ref_dir
    summed = np.zeros(3)
    for d, ang, i, i0 in axes:
        summed += d * ang * (1.0 if d @ ref_dir >= 0 else -1.0)
    a = summed / np.linalg.norm(summed)
    for d, ang, i, i0 in axes:
        angle_guess[i] = ang * (1.0 if d @ a >= 0 else -1.0)
    for g in groups:
        angle_guess[[i for i, p in enumerate(poses) if p.group == g][0]] = 0.0
    A = np.concatenate(A_rows)
    b = np.concatenate(b_rows)
    p, *_ = np.linalg.lstsq(A, b, rcond=None)
    return a, p, ref, angle_guess


def calibrate_observations(poses, board: Board, camera_size, projector_size, *, proj_k3: bool = False,
                           progress=None) -> dict:
    """Calibrate from per-pose observations.

    Parameters
    ----------
    poses : list of PoseObservation
    board : Board
    camera_size, projector_size : (int, int)
    proj_k3 : bool
        Estimate the projector's k3 too (projector lenses rarely need it; it costs stability).

    Returns
    -------
    dict
        ``rig`` (RigGeometry, or None for the axis-less case in ``rig_no_turntable``), ``rms``,
        ``camera``/``projector`` models, per-pose figures, rejected counts.
    """
    t_start = time.perf_counter()
    report = progress or (lambda f, m: None)
    usable = [p for p in poses if int(p.proj_ok.sum()) >= MIN_POSE_CORNERS]
    if len(usable) < MIN_POSES:
        raise InputError(f"only {len(usable)} poses have at least {MIN_POSE_CORNERS} corners with projector "
                         f"coordinates (need {MIN_POSES})",
                         hint="too few decoded pixels around the corners: check focus, exposure and that "
                              "the projector lights the whole board")
    poses = usable
    warnings = []
    for g in sorted({p.group for p in poses if p.group is not None}):
        members = [p for p in poses if p.group == g]
        if len(members) < 2:
            warnings.append(f"only one usable turntable view ({members[0].name}): no turntable axis; "
                            "it is used as a free pose")
            poses = [dataclasses.replace(p, group=None) if p.group == g else p for p in poses]
    # 1. Camera alone (every corner of every pose).
    report(0.55, "calibrating the camera")
    cam_rms, Kc, dc, rv_c, tv_c, keep_c, rej_c = _calibrate_device(
        [p.object_points for p in poses], [p.cam_corners for p in poses], camera_size, 0, "camera")
    # 2. Projector alone (corners carried over by local homographies).
    report(0.65, "calibrating the projector")
    pflags = 0 if proj_k3 else cv2.CALIB_FIX_K3
    proj_rms, Kp, dp, rv_p, tv_p, keep_p, rej_p = _calibrate_device(
        [p.object_points[p.proj_ok] for p in poses], [p.proj_corners[p.proj_ok] for p in poses],
        projector_size, pflags, "projector")
    # 3. First projector pose: the median over poses of projector-from-camera.
    Rs, ts = [], []
    for rc, tc, rp, tp in zip(rv_c, tv_c, rv_p, tv_p):
        R_c, R_p = _rodrigues(rc), _rodrigues(rp)
        R = R_p @ R_c.T
        Rs.append(R)
        ts.append(tp.ravel() - R @ tc.ravel())
    R_pc = _average_rotation(Rs)
    t_pc = np.median(np.array(ts), axis=0)
    board_poses = [(_rodrigues(r), t.ravel()) for r, t in zip(rv_c, tv_c)]
    # 4. Joint adjustment (with the turntable if there are turntable views).
    report(0.75, "joint adjustment of camera, projector and turntable")
    groups = sorted({p.group for p in poses if p.group is not None})
    axis = None
    if groups:
        a, pnt, ref, ang = _init_axis(poses, board_poses, groups)
        axis = (a, pnt, ref, ang)
    adj = _Adjustment(poses, _intr_vector(Kc, dc), _intr_vector(Kp, dp), R_pc, t_pc, board_poses, axis,
                      proj_k3=proj_k3)
    for i, (kc, kp) in enumerate(zip(keep_c, keep_p)):
        adj.use_cam[i] &= kc
        idx = np.flatnonzero(poses[i].proj_ok)
        adj.use_proj[i][idx[~kp]] = False
    x = adj.solve()
    rejected_joint = 0
    for _ in range(2):
        ec, ep = adj.point_errors(x)
        all_err = np.concatenate(ec + ep)
        limit = max(4.0 * _robust_sigma(all_err), 0.25)
        # Errors are over the used points only: map them back.
        newly = 0
        for i in range(len(poses)):
            for use, err in ((adj.use_cam[i], ec[i]), (adj.use_proj[i], ep[i])):
                idx = np.flatnonzero(use)
                bad = idx[err > limit]
                use[bad] = False
                newly += bad.size
        if newly == 0:
            break
        rejected_joint += newly
        x = adj.solve(x)
    u = adj.unpack(x)
    ec, ep = adj.point_errors(x)
    all_err = np.concatenate(ec + ep)
    stereo_rms = float(np.sqrt(np.mean(all_err ** 2)))
    cam_err = np.concatenate(ec)
    proj_err = np.concatenate(ep)
    camera = _intr_to_model(u["cam"], camera_size)
    projector = _intr_to_model(u["proj"], projector_size)
    result = {
        "camera": camera,
        "projector": projector,
        "R_proj_from_cam": u["R_pc"],
        "t_proj_from_cam": np.asarray(u["t_pc"], float),
        "rms": {"camera": cam_rms, "projector": proj_rms, "stereo": stereo_rms,
                "joint_camera": float(np.sqrt(np.mean(cam_err ** 2))),
                "joint_projector": float(np.sqrt(np.mean(proj_err ** 2)))},
        "rejected": {"camera": rej_c, "projector": rej_p, "joint": rejected_joint},
        "corners_used": {"camera": int(cam_err.size), "projector": int(proj_err.size)},
        "poses": [],
        "turntable": None,
        "warnings": warnings,
    }
    for i, p in enumerate(poses):
        entry = {"name": p.name, "corners": int(len(p.ids)), "projector_corners": int(p.proj_ok.sum()),
                 "camera_rms": float(np.sqrt(np.mean(ec[i] ** 2))) if ec[i].size else None,
                 "projector_rms": float(np.sqrt(np.mean(ep[i] ** 2))) if ep[i].size else None,
                 "median_support": int(np.median(p.support[p.proj_ok])) if p.proj_ok.any() else 0}
        if p.group is not None:
            # Fitted angles are relative to the group's first view; with commanded angles, give them
            # the same origin.
            first = poses[adj.first_of_group[p.group]]
            origin = float(np.degrees(first.angle)) if first.angle is not None else 0.0
            entry["turntable_group"] = int(p.group)
            entry["turntable_angle_deg"] = origin + float(np.degrees(u["angles"][i]))
            if p.angle is not None:
                entry["commanded_angle_deg"] = float(np.degrees(p.angle))
        result["poses"].append(entry)
    if groups:
        a, pnt = u["axis_dir"], u["axis_point"]
        # Put the axis point on the table top: the lowest point of the board's plate along the axis.
        x0, y0, x1, y1 = board.plate
        plate = np.array([[x0, y0, 0], [x1, y0, 0], [x0, y1, 0], [x1, y1, 0]], float)
        heights = []
        for i, p in enumerate(poses):
            if p.group is None:
                continue
            R, t = u["poses"][i]
            heights.append(((plate @ R.T + t) - pnt) @ a)
        table = pnt + a * float(np.min(heights))
        result["turntable"] = {"axis_point_cam": table, "axis_dir_cam": a,
                               "angles_deg": [e.get("turntable_angle_deg") for e in result["poses"]
                                              if "turntable_group" in e],
                               "axis_points_up": bool(a @ np.array([0.0, -1.0, 0.0]) > 0)}
        angle_err = [e["turntable_angle_deg"] - e["commanded_angle_deg"] for e in result["poses"]
                     if "commanded_angle_deg" in e]
        if angle_err:
            # Commanded angles are relative to each group's first view: compare differences.
            result["turntable"]["commanded_angle_rms_deg"] = _relative_angle_rms(result["poses"])
    result["timings_s"] = {"adjust": time.perf_counter() - t_start}
    return result


def _relative_angle_rms(pose_entries) -> float:
    by_group: dict = {}
    for e in pose_entries:
        if "commanded_angle_deg" in e:
            by_group.setdefault(e["turntable_group"], []).append(e)
    errs = []
    for members in by_group.values():
        c0, f0 = members[0]["commanded_angle_deg"], members[0]["turntable_angle_deg"]
        errs += [(m["turntable_angle_deg"] - f0) - (m["commanded_angle_deg"] - c0) for m in members[1:]]
    return float(np.sqrt(np.mean(np.square(errs)))) if errs else 0.0


def result_document(result: dict, *, board: Board, sequence: str, observations, extra=None) -> dict:
    """The CALIB document of a calibration result."""
    tt = result.get("turntable")
    skipped = {o.name: o.skipped for o in observations if o.skipped}
    rms = {"camera": result["rms"]["camera"], "projector": result["rms"]["projector"],
           "stereo": result["rms"]["stereo"]}
    extra_doc = {
        "board": board.to_json(),
        "sequence": sequence,
        "rms_joint": {"camera": result["rms"]["joint_camera"], "projector": result["rms"]["joint_projector"]},
        "corners_used": result["corners_used"],
        "rejected_corners": result["rejected"],
        "poses": result["poses"],
        "skipped_corners": skipped,
        "turntable": None if tt is None else {
            "angles_deg": tt["angles_deg"], "axis_points_up": tt["axis_points_up"],
            **({"commanded_angle_rms_deg": tt["commanded_angle_rms_deg"]} if "commanded_angle_rms_deg" in tt else {}),
        },
    }
    if extra:
        extra_doc.update(extra)
    return calibration_document(
        camera=result["camera"], projector=result["projector"], R_proj_from_cam=result["R_proj_from_cam"],
        t_proj_from_cam=result["t_proj_from_cam"],
        turntable_axis_point_cam=None if tt is None else tt["axis_point_cam"],
        turntable_axis_dir_cam=None if tt is None else tt["axis_dir_cam"], rms=rms, extra=extra_doc)


def summary(result: dict, observations, problems, out_path, timings) -> dict:
    """The JSON-able summary both entry points return (what ``rig calibrate --json`` prints)."""
    tt = result.get("turntable")
    return {
        "calibration": None if out_path is None else str(out_path),
        "camera_rms": result["rms"]["camera"],
        "projector_rms": result["rms"]["projector"],
        "stereo_rms": result["rms"]["stereo"],
        "poses": len(result["poses"]),
        "poses_skipped": problems + result.get("warnings", []),
        "corners": result["corners_used"]["camera"],
        "projector_corners": result["corners_used"]["projector"],
        "corners_without_projector": sum(len(o.skipped) for o in observations),
        "corner_warnings": [f"{o.name}: {len(o.skipped)} of {len(o.ids)} corners could not be carried to the "
                            f"projector ({o.skipped[0]})" for o in observations if o.skipped],
        "rejected_corners": result["rejected"],
        "camera": result["camera"].to_json(),
        "projector": result["projector"].to_json(),
        "R_proj_from_cam": np.asarray(result["R_proj_from_cam"]).tolist(),
        "t_proj_from_cam": np.asarray(result["t_proj_from_cam"]).tolist(),
        "turntable": None if tt is None else {
            "axis_point_cam": np.asarray(tt["axis_point_cam"]).tolist(),
            "axis_dir_cam": np.asarray(tt["axis_dir_cam"]).tolist(),
            "angles_deg": tt["angles_deg"], "axis_points_up": tt["axis_points_up"]},
        "timings_s": timings,
    }


# ------------------------------------------------------------------------------------------------
# Entry points
# ------------------------------------------------------------------------------------------------
def _expand(patterns) -> list:
    if isinstance(patterns, (str, Path)):
        patterns = [patterns]
    folders = []
    for pat in patterns:
        pat = str(pat)
        matches = sorted(_glob.glob(pat)) if any(ch in pat for ch in "*?[") else [pat]
        folders += [Path(m) for m in matches if Path(m).is_dir()]
    return folders


def _read_angle(folder: Path):
    meta = folder / "capture.json"
    if not meta.exists():
        return None
    try:
        data = json.loads(meta.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"capture.json is not valid JSON: {exc.msg}", path=meta) from None
    for key in ("turntable_angle_deg", "angle_deg"):
        if key in data:
            return math.radians(float(data[key]))
    return None


def calibrate_captures(capture_dirs, *, sequence: str, projector_size, board: str | Board = "chessboard",
                       board_corners=(9, 7), square: float = 15.0, out_path=None, turntable_dirs=(),
                       turntable_angles=None, board_margin: float | None = None, white_threshold: float = 5.0,
                       black_threshold: float = 10.0, proj_k3: bool = False, progress=None) -> dict:
    """Calibrate from capture folders on disk.

    Parameters
    ----------
    capture_dirs : str or list of str
        Folders (or glob patterns such as ``'DIR/capture_*'``), one board pose each, holding the
        sequence's images sorted by name.
    sequence : {"opencv-graycode", "phase"}
        ``opencv-graycode``: OpenCV's GrayCodePattern images for ``projector_size`` then white and
        black (42 images for 1024x768). ``phase``: the phase-shifting sequence of ``sequence.json``
        in the folder, else the default 4-step sequence with columns and rows.
    projector_size : (int, int)
    board : "chessboard", "charuco" or Board
    board_corners : (int, int)
        Inner corners ``(cols, rows)``.
    square : float
        Square side, mm.
    out_path : path, optional
        Where to write the CALIB JSON (atomically). Nothing is written when None.
    turntable_dirs : str or list of str
        Capture folders of the board standing on the turntable at several angles, in angle order.
    turntable_angles : sequence of float, optional
        Commanded angles (degrees) of ``turntable_dirs``; else ``capture.json``'s
        ``turntable_angle_deg`` in each folder, else free (fitted).
    white_threshold, black_threshold : float
        Gray-code decoding thresholds (pattern/inverse and white/black), image units. The white/black
        threshold is lower than OpenCV's 40 so that the board's black squares still decode.
    progress : callable, optional
        ``progress(fraction, message)``.

    Returns
    -------
    dict
        The summary (see :func:`summary`).

    Raises
    ------
    InputError
        No folders, wrong image counts, inconsistent image sizes, too few usable poses.
    """
    summary_, _ = _calibrate_captures(
        capture_dirs, sequence=sequence, projector_size=projector_size, board=board, board_corners=board_corners,
        square=square, out_path=out_path, turntable_dirs=turntable_dirs, turntable_angles=turntable_angles,
        board_margin=board_margin, white_threshold=white_threshold, black_threshold=black_threshold,
        proj_k3=proj_k3, progress=progress)
    return summary_


def _calibrate_captures(capture_dirs, *, sequence, projector_size, board, board_corners, square, out_path,
                        turntable_dirs, turntable_angles, board_margin, white_threshold, black_threshold, proj_k3,
                        progress):
    t0 = time.perf_counter()
    report = progress or (lambda f, m: None)
    if sequence not in SEQUENCES:
        raise InputError(f"unknown sequence {sequence!r}", hint=f"use one of {', '.join(SEQUENCES)}")
    if not isinstance(board, Board):
        board = Board(board, tuple(board_corners), square, margin=board_margin)
    projector_size = tuple(int(v) for v in projector_size)
    free_dirs = _expand(capture_dirs)
    tt_dirs = _expand(turntable_dirs) if turntable_dirs else []
    if not free_dirs and not tt_dirs:
        raise InputError(f"no capture folders match {capture_dirs!r}",
                         hint="give a glob such as 'DIR/capture_*' (quoted) or folder names")
    if turntable_angles is not None and len(turntable_angles) != len(tt_dirs):
        raise InputError(f"{len(turntable_angles)} turntable angles for {len(tt_dirs)} turntable folders")
    entries = [(d, None, None) for d in free_dirs]
    for k, d in enumerate(tt_dirs):
        ang = math.radians(float(turntable_angles[k])) if turntable_angles is not None else _read_angle(d)
        entries.append((d, 0, ang))
    observations, problems = [], []
    camera_size = None
    for n, (folder, group, angle) in enumerate(entries):
        report(0.5 * n / len(entries), f"decoding {folder.name}")
        if sequence == "opencv-graycode":
            spec = SequenceSpec("opencv-graycode", projector_size, white_threshold, black_threshold)
        else:
            spec = SequenceSpec("phase", projector_size, phase=phase_sequence_for(projector_size, folder))
        stack = read_capture(folder, spec.n_images, spec.description)
        size = (stack.shape[2], stack.shape[1])
        if camera_size is None:
            camera_size = size
        elif size != camera_size:
            raise InputError(f"images are {size[0]}x{size[1]} but those of {entries[0][0]} are "
                             f"{camera_size[0]}x{camera_size[1]}", path=folder,
                             hint="all poses must be captured in the same camera mode")
        texture, column, row, valid, discrete = decode_stack(stack, spec)
        obs = observe_pose(str(folder), texture, column, row, valid, board, discrete=discrete, group=group,
                           angle=angle)
        if obs is None:
            msg = f"{folder}: the {board.kind} ({board.corners[0]}x{board.corners[1]} corners) was not found"
            log.warning(msg)
            problems.append(msg)
            continue
        if int(obs.proj_ok.sum()) < MIN_POSE_CORNERS:
            msg = (f"{folder}: too few decoded pixels around the corners: {int(obs.proj_ok.sum())} of "
                   f"{len(obs.ids)} corners reach the projector (first problem: "
                   f"{obs.skipped[0] if obs.skipped else 'none'})")
            log.warning(msg)
            problems.append(msg)
            continue
        if obs.skipped:
            log.info("%s: %d corners without projector coordinates", folder, len(obs.skipped))
        observations.append(obs)
    t_decode = time.perf_counter() - t0
    if len(observations) < MIN_POSES:
        detail = "; ".join(problems) if problems else "no usable poses"
        raise InputError(f"only {len(observations)} usable board poses (need {MIN_POSES}): {detail}",
                         hint="capture more poses with the whole board in view and lit by the projector")
    result = calibrate_observations(observations, board, camera_size, projector_size, proj_k3=proj_k3,
                                    progress=report)
    timings = {"decode_and_corners": round(t_decode, 3), "calibrate": round(time.perf_counter() - t0 - t_decode, 3),
               "total": round(time.perf_counter() - t0, 3)}
    if out_path is not None:
        doc = result_document(result, board=board, sequence=sequence, observations=observations,
                              extra={"captures": [str(e[0]) for e in entries], "poses_skipped": problems})
        save_calibration(out_path, doc)
    report(1.0, "calibration done")
    return summary(result, observations, problems, out_path, timings), result


def truth_errors(result, truth: RigGeometry) -> dict:
    """How far a calibration is from a known rig (the simulator's truth).

    Parameters
    ----------
    result : dict or RigGeometry or path
        A summary returned by :func:`calibrate_captures` / :func:`calibrate_sim`, a RigGeometry, or
        a CALIB file.
    truth : RigGeometry
    """
    result = _as_result(result)
    out = {}
    for name, model, true in (("camera", result["camera"], truth.camera),
                              ("projector", result["projector"], truth.projector)):
        K, Kt = model.K, true.K
        out[name] = {"fx_rel": float(K[0, 0] / Kt[0, 0] - 1), "fy_rel": float(K[1, 1] / Kt[1, 1] - 1),
                     "cx_px": float(K[0, 2] - Kt[0, 2]), "cy_px": float(K[1, 2] - Kt[1, 2])}
    R, t = result["R_proj_from_cam"], result["t_proj_from_cam"]
    dR = R @ truth.R_proj_from_cam.T
    out["projector_rotation_deg"] = float(np.degrees(np.linalg.norm(cv2.Rodrigues(dR)[0])))
    out["projector_translation_mm"] = float(np.linalg.norm(t - truth.t_proj_from_cam))
    # The projector's centre is what triangulation uses; report its error too.
    c = -R.T @ t
    out["projector_centre_mm"] = float(np.linalg.norm(c - truth.projector_center_cam))
    tt = result.get("turntable")
    if tt is not None:
        a, p = np.asarray(tt["axis_dir_cam"]), np.asarray(tt["axis_point_cam"])
        at, pt = truth.turntable_axis_dir_cam, truth.turntable_axis_point_cam
        out["turntable_axis_deg"] = float(np.degrees(np.arccos(np.clip(a @ at, -1, 1))))
        d = p - pt
        out["turntable_axis_offset_mm"] = float(np.linalg.norm(d - at * (d @ at)))  # off the true line
        out["turntable_height_mm"] = float(d @ at)  # along the axis: where the table top is
    return out


def _as_result(obj) -> dict:
    """Camera, projector, pose and turntable of a summary, a RigGeometry or a CALIB file."""
    if isinstance(obj, (str, Path)):
        from .calibration import load_calibration

        obj = load_calibration(obj, require_turntable=False)
    if isinstance(obj, RigGeometry):
        return {"camera": obj.camera, "projector": obj.projector, "R_proj_from_cam": obj.R_proj_from_cam,
                "t_proj_from_cam": obj.t_proj_from_cam,
                "turntable": {"axis_dir_cam": obj.turntable_axis_dir_cam, "axis_point_cam": obj.turntable_axis_point_cam}}
    out = dict(obj)
    for key in ("camera", "projector"):
        if isinstance(out[key], dict):
            out[key] = PinholeModel.from_json(out[key])
    out["R_proj_from_cam"] = np.asarray(out["R_proj_from_cam"], float)
    out["t_proj_from_cam"] = np.asarray(out["t_proj_from_cam"], float)
    return out
