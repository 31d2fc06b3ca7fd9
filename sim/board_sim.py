"""A printed calibration board on a plane, seen by the simulated camera under projected patterns.

A plane is analytic, so every camera ray is intersected with it in numpy (no ray casting). The
radiometry and the sensor are those of :mod:`sim.structured_light_sim` (:class:`SimOptics`):
projector gamma and defocus, Lambertian shading ``cos(theta_p) (r_ref / r_p)^2`` plus ambient, times
the albedo; shot and read noise, quantisation and saturation. Two things are added that matter for
corner localisation: the pixel's area (a chessboard's edges are box-filtered over each pixel's
footprint on the board analytically; a textured board such as ChArUco is averaged over 4 x 4 samples
per pixel) and an optional Gaussian camera defocus.

Board poses are ``(R, t)`` with ``X_cam = R @ X_board + t`` (see :mod:`rig.board` for the board frame).
The printed area (:attr:`Board.extent`) is surrounded by the board's white margin; beyond the plate
(:attr:`Board.plate`) lies a darker backing in the same plane.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rig.board import Board
from rig.camera_model import RigGeometry
from sim.structured_light_sim import SimOptics


@dataclass(frozen=True)
class BoardLook:
    """Reflectances of the printed board and its surroundings, and the camera's defocus.

    Attributes
    ----------
    black, white : float
        Albedo of the printed black squares and the white paper.
    backing : float
        Albedo of the plane beyond the board's plate (:attr:`Board.plate`).
    camera_blur_px : float
        Gaussian defocus of the camera, standard deviation in camera pixels (0 = sharp).
    """

    black: float = 0.06
    white: float = 0.85
    backing: float = 0.3
    camera_blur_px: float = 0.5


@dataclass(frozen=True, eq=False)
class BoardViewTruth:
    """Ground truth of one board pose (maps ``(h, w)`` over the camera image)."""

    R_cam_from_board: np.ndarray
    t_cam_from_board: np.ndarray
    albedo: np.ndarray
    shading: np.ndarray
    proj_uv: np.ndarray
    lit: np.ndarray
    corners_cam: np.ndarray  # (n, 2) true image positions of the board's corners
    corners_proj: np.ndarray  # (n, 2) true projector positions of the board's corners


def _even_measure(t: np.ndarray) -> np.ndarray:
    """Signed measure of the even cells ``[2k, 2k + 1)`` between 0 and ``t``."""
    half = np.floor(t / 2.0)
    return half + np.clip(t - 2.0 * half, 0.0, 1.0)


def _box_cells(t: np.ndarray, width: np.ndarray, lo: float, hi: float):
    """Fractions of a pixel covered by even and by odd cells of ``t`` inside ``[lo, hi]``.

    The pixel covers ``[t - width / 2, t + width / 2]`` (a box filter, exact in one dimension).
    """
    width = np.maximum(width, 1e-9)
    a = np.clip(t - width / 2, lo, hi)
    b = np.clip(t + width / 2, lo, hi)
    even = (_even_measure(b) - _even_measure(a)) / width
    odd = (b - a) / width - even
    return even, odd


class BoardSim:
    """Renders a board at given poses under any projector image.

    Parameters
    ----------
    rig : RigGeometry
    board : Board
    optics : SimOptics
    look : BoardLook
    """

    def __init__(self, rig: RigGeometry, board: Board, optics: SimOptics = SimOptics(),
                 look: BoardLook = BoardLook()):
        self.rig = rig
        self.board = board
        self.optics = optics
        self.look = look
        self._texture = None
        if board.kind == "charuco":
            # Fine enough that a texel is well below a camera pixel's footprint on the board.
            self._texture = board.texture(px_per_mm=12.0)

    def truth(self, R_cam_from_board, t_cam_from_board) -> BoardViewTruth:
        """Geometry and albedo of one board pose."""
        rig, board, look = self.rig, self.board, self.look
        R = np.asarray(R_cam_from_board, float)
        t = np.asarray(t_cam_from_board, float).reshape(3)
        cam = rig.camera
        w, h = cam.size
        rays = cam.pixel_rays  # (h, w, 3)
        normal = R[:, 2]
        denom = rays @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (normal @ t) / denom
        front = np.isfinite(s) & (s > 0)
        P = rays * np.where(front, s, np.nan)[..., None]  # (h, w, 3) camera frame
        Pb = (P - t) @ R  # board frame: R^T (P - t)
        x, y = Pb[..., 0], Pb[..., 1]
        albedo = self._albedo(x, y)
        albedo[~front] = 0.0
        # Projector: position in its image, incidence and distance.
        P_flat = P.reshape(-1, 3)
        uv = np.full((P_flat.shape[0], 2), np.nan)
        ok = front.ravel()
        uv[ok] = rig.projector.project(rig.cam_to_proj(P_flat[ok]))
        c_p = rig.projector_center_cam
        to_p = c_p - P_flat
        r_p = np.linalg.norm(to_p, axis=1)
        n_toward_cam = normal if (normal @ (-t)) > 0 else -normal  # the side the camera sees
        cos_p = (to_p @ n_toward_cam) / r_p
        pw, ph = rig.projector.size
        inside = (uv[:, 0] >= -0.5) & (uv[:, 0] <= pw - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= ph - 0.5)
        lit = ok & inside & (cos_p > 1e-3)
        shading = np.where(lit, np.clip(cos_p, 0, 1) * (self.optics.reference_distance / r_p) ** 2, 0.0)
        obj = board.object_points()
        corners_cam = cam.project(obj @ R.T + t)
        corners_proj = rig.projector.project(rig.cam_to_proj(obj @ R.T + t))
        return BoardViewTruth(R_cam_from_board=R, t_cam_from_board=t, albedo=albedo,
                              shading=shading.reshape(h, w), proj_uv=uv.reshape(h, w, 2),
                              lit=lit.reshape(h, w), corners_cam=corners_cam, corners_proj=corners_proj)

    def _albedo(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        board, look = self.board, self.look
        x0, y0, x1, y1 = board.extent
        px0, py0, px1, py1 = board.plate
        with np.errstate(invalid="ignore"):
            on_plate = (x >= px0) & (x <= px1) & (y >= py0) & (y <= py1)
            printed = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        if board.kind == "chessboard":
            tx, ty = x / board.square, y / board.square
            # Pixel footprint in squares: the gradient of the board coordinates over the image.
            wx = np.hypot(*np.gradient(np.nan_to_num(tx)))
            wy = np.hypot(*np.gradient(np.nan_to_num(ty)))
            cols, rows = board.corners
            ex, ox = _box_cells(tx, wx, -1.0, cols + 0.0)
            ey, oy = _box_cells(ty, wy, -1.0, rows + 0.0)
            # Black where the cell indices (floor) have an even sum: the first square is black.
            blackness = np.nan_to_num(ex * ey + ox * oy)
            printed_albedo = look.white + (look.black - look.white) * blackness
            albedo = np.where(on_plate, printed_albedo, look.backing)
        else:
            image, px_per_mm = self._texture
            mx = (x - x0) * px_per_mm - 0.5
            my = (y - y0) * px_per_mm - 0.5
            tex = look.black + (look.white - look.black) * (image.astype(np.float32) / 255.0)
            # Pixel area: average 4 x 4 samples spread over each pixel's footprint on the board (the
            # local Jacobian of the texture coordinates over the image places them).
            dmx_dv, dmx_du = np.gradient(np.nan_to_num(mx))
            dmy_dv, dmy_du = np.gradient(np.nan_to_num(my))
            mx, my = np.nan_to_num(mx, nan=-1e6), np.nan_to_num(my, nan=-1e6)
            offsets = (np.arange(4) + 0.5) / 4 - 0.5
            sampled = np.zeros(x.shape, np.float32)
            for a in offsets:
                for b in offsets:
                    sx = (mx + a * dmx_du + b * dmx_dv).astype(np.float32)
                    sy = (my + a * dmy_du + b * dmy_dv).astype(np.float32)
                    sampled += cv2.remap(tex, sx, sy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                         borderValue=float(look.white))
            sampled /= offsets.size ** 2
            albedo = np.where(on_plate, np.where(printed, sampled, look.white), look.backing)
        return np.where(np.isfinite(x), albedo, 0.0).astype(np.float64)

    def projector_light(self, pattern: np.ndarray) -> np.ndarray:
        """Linear light of a projector image after gamma and defocus, ``(ph, pw)`` float32."""
        scale = 255.0 if np.asarray(pattern).dtype == np.uint8 else 1.0
        light = np.clip(np.asarray(pattern, np.float32) / np.float32(scale), 0, 1) ** np.float32(self.optics.projector_gamma)
        if self.optics.projector_blur_px > 0:
            light = cv2.GaussianBlur(light, (0, 0), self.optics.projector_blur_px, borderType=cv2.BORDER_REPLICATE)
        return light

    def expected(self, view: BoardViewTruth, pattern: np.ndarray | None = None, *, exposure: float = 1.0,
                 light: np.ndarray | None = None) -> np.ndarray:
        """Noise-free image (output units, float32, not clipped) of one pose under one pattern.

        ``light`` (from :meth:`projector_light`) may be given instead of ``pattern`` to reuse it.
        """
        o = self.optics
        if light is None:
            light = self.projector_light(pattern)
        uv = np.nan_to_num(view.proj_uv, nan=-1e6).astype(np.float32)
        sampled = cv2.remap(light, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                            borderValue=0.0)
        irr = sampled * view.shading.astype(np.float32) + np.float32(o.ambient)
        value = irr * view.albedo.astype(np.float32) * np.float32(o.signal_electrons * exposure * o.gain)
        if self.look.camera_blur_px > 0:
            value = cv2.GaussianBlur(value, (0, 0), self.look.camera_blur_px, borderType=cv2.BORDER_REPLICATE)
        return value

    def render(self, view: BoardViewTruth, pattern: np.ndarray | None = None, *, exposure: float = 1.0, rng=None,
               light: np.ndarray | None = None) -> np.ndarray:
        """One captured image: shot and read noise, rounding, saturation (uint8 or uint16)."""
        rng = np.random.default_rng() if rng is None else rng
        o = self.optics
        mean_e = self.expected(view, pattern, exposure=exposure, light=light) / np.float32(o.gain)
        sigma = np.sqrt(np.maximum(mean_e, 0) + np.float32(o.read_noise_e ** 2))
        e = mean_e + sigma * rng.standard_normal(mean_e.shape, dtype=np.float32)
        value = np.clip(np.rint(e * np.float32(o.gain)), 0, o.max_value)
        return value.astype(np.uint8 if o.bits <= 8 else np.uint16)

    def render_sequence(self, view: BoardViewTruth, patterns, *, exposure: float = 1.0, rng=None) -> np.ndarray:
        """Every projector image of ``patterns`` (k, ph, pw) at one pose: ``(k, h, w)``."""
        rng = np.random.default_rng() if rng is None else rng
        return np.stack([self.render(view, p, exposure=exposure, rng=rng) for p in patterns])


def board_pose_facing(rig: RigGeometry, board: Board, *, distance: float, tilt_x: float = 0.0,
                      tilt_y: float = 0.0, spin: float = 0.0, offset=(0.0, 0.0)) -> tuple:
    """A board pose whose centre lies on the camera's view direction at ``distance``, turned.

    Parameters
    ----------
    distance : float
        Camera-to-board-centre distance along the optical axis, mm.
    tilt_x, tilt_y, spin : float
        Rotations (radians) of the board about its own x and y axes and its normal, from facing the
        camera squarely (board x right, y down in the image).
    offset : (float, float)
        Shift of the board centre in the camera's x and y, mm.

    Returns
    -------
    R, t : (3, 3), (3,) float
        ``X_cam = R @ X_board + t``.
    """
    def rot(axis, a):
        return cv2.Rodrigues(np.asarray(axis, float) * a)[0]

    R = rot([1, 0, 0], tilt_x) @ rot([0, 1, 0], tilt_y) @ rot([0, 0, 1], spin)
    x0, y0, x1, y1 = board.extent
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    centre_c = np.array([offset[0], offset[1], distance])
    t = centre_c - R @ centre_b
    return R, t


def default_free_poses(rig: RigGeometry, board: Board) -> list:
    """Five hand-held board poses, tilted by 20 to 25 degrees each way, about 400 mm away."""
    spec = [
        dict(distance=390.0, tilt_x=0.38, tilt_y=0.02, spin=0.05, offset=(-5.0, 5.0)),
        dict(distance=410.0, tilt_x=-0.36, tilt_y=0.10, spin=-0.04, offset=(5.0, -5.0)),
        dict(distance=400.0, tilt_x=0.05, tilt_y=0.42, spin=0.08, offset=(0.0, 0.0)),
        dict(distance=400.0, tilt_x=0.12, tilt_y=-0.40, spin=-0.06, offset=(8.0, 0.0)),
        dict(distance=420.0, tilt_x=0.26, tilt_y=0.30, spin=-0.10, offset=(-8.0, 4.0)),
    ]
    return [board_pose_facing(rig, board, **s) for s in spec]


def board_on_turntable(rig: RigGeometry, board: Board, angle: float, *, offset_toward_camera: float = 0.0):
    """Pose of a board standing upright on the turntable, facing the camera at angle 0.

    The board's plane holds the axis (moved ``offset_toward_camera`` mm towards the camera), its
    columns run horizontally, and the outer edge of its plate (:attr:`Board.plate`) touches the
    table top, the turntable frame's ``z = 0``.

    Returns
    -------
    R, t : (3, 3), (3,) float
        ``X_cam = R @ X_board + t`` at turntable ``angle`` (radians).
    """
    x0, y0, x1, y1 = board.plate
    # Board axes in the turntable frame: x along the table's y, y down (-z), z away from the camera.
    R_tb = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    t_tb = np.array([offset_toward_camera, -(x0 + x1) / 2.0, y1])
    R_ct, t_ct = rig.cam_from_turntable(angle)
    return R_ct @ R_tb, R_ct @ t_tb + t_ct


def simulate_calibration_captures(rig: RigGeometry, board: Board, *, rng, poses=None,
                                  sequence: str = "opencv-graycode",
                                  turntable_angles_deg=(-40.0, -20.0, 0.0, 20.0, 40.0), optics=None,
                                  look=None, out_dir=None, progress=None) -> dict:
    """Render every calibration view: free poses, then the board on the turntable at each angle.

    Parameters
    ----------
    rig : RigGeometry
        The true rig.
    board : Board
    rng : numpy.random.Generator
    poses : list of (R, t), optional
        Free poses; default :func:`default_free_poses`.
    sequence : {"opencv-graycode", "phase"}
    turntable_angles_deg : sequence of float
    optics : SimOptics, optional
    look : BoardLook, optional
    out_dir : path, optional
        Write each view as a capture folder in the real captures' layout: ``capture_NN/`` (free
        poses) and ``turntable_NN/`` (with ``capture.json`` holding ``turntable_angle_deg``), each
        with ``graycode_00.png ...`` (or ``phase_00.png ...`` and ``sequence.json``).

    Returns
    -------
    dict
        ``views`` (name, images, group, angle, truth), ``spec`` (rig.calibrating.SequenceSpec),
        ``capture_dirs`` and ``turntable_dirs`` (when written).
    """
    from pathlib import Path

    from geometry.files import atomic_write_json
    from rig.calibrating import SequenceSpec, phase_sequence_for
    from rig.graycode import graycode_patterns

    report = progress or (lambda f, m: None)
    sim = BoardSim(rig, board, optics or SimOptics(), look or BoardLook())
    if sequence == "opencv-graycode":
        spec = SequenceSpec("opencv-graycode", rig.projector.size)
        patterns = graycode_patterns(rig.projector.size)
        stem = "graycode"
    else:
        from rig.patterns import phase_patterns

        spec = SequenceSpec("phase", rig.projector.size, phase=phase_sequence_for(rig.projector.size))
        patterns = phase_patterns(spec.phase)
        stem = "phase"
    free = default_free_poses(rig, board) if poses is None else list(poses)
    plan = [(f"capture_{k:02d}", R, t, None, None) for k, (R, t) in enumerate(free)]
    for k, a in enumerate(turntable_angles_deg):
        R, t = board_on_turntable(rig, board, np.radians(a))
        plan.append((f"turntable_{k:02d}", R, t, 0, float(np.radians(a))))
    views, capture_dirs, turntable_dirs = [], [], []
    for n, (name, R, t, group, angle) in enumerate(plan):
        report(0.3 * n / len(plan), f"ray casting {name}")
        truth = sim.truth(R, t)
        h, w = truth.lit.shape
        views.append({"name": name, "images": np.empty((len(patterns), h, w),
                                                       np.uint8 if sim.optics.bits <= 8 else np.uint16),
                      "group": group, "angle": angle, "truth": truth})
    # Pattern by pattern, so that each pattern's projector light (gamma, defocus) is computed once.
    for i, pattern in enumerate(patterns):
        report(0.3 + 0.6 * i / len(patterns), f"rendering pattern {i + 1} of {len(patterns)}")
        light = sim.projector_light(pattern)
        for view in views:
            view["images"][i] = sim.render(view["truth"], light=light, rng=rng)
    for view, (name, R, t, group, angle) in zip(views, plan):
        images = view["images"]
        if out_dir is not None:
            folder = Path(out_dir) / name
            folder.mkdir(parents=True, exist_ok=True)
            for i, img in enumerate(images):
                cv2.imwrite(str(folder / f"{stem}_{i:02d}.png"), img)
            if sequence == "phase":
                atomic_write_json(folder / "sequence.json", spec.phase.to_json())
            if group is not None:
                atomic_write_json(folder / "capture.json", {"turntable_angle_deg": float(np.degrees(angle))})
                turntable_dirs.append(str(folder))
            else:
                capture_dirs.append(str(folder))
    report(1.0, "rendered")
    return {"views": views, "spec": spec, "capture_dirs": capture_dirs, "turntable_dirs": turntable_dirs}
