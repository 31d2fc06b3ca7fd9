"""Simulated rigs at other working distances and baselines than the desktop default, and flat targets.

Real rigs are not all a desktop scanner at 400 mm: a recorded Gray-code dataset had a 1280 x 1024
camera and a 1024 x 768 projector looking at a board 3.6 m away, where one projector column is
about 10 mm of depth; another had the projector 620 mm *above* the camera, where a row carries the
depth and a column almost none. :func:`rig_at` builds such a rig (camera at the origin, projector
beside, above or diagonally off it, both aimed at a point ``distance_mm`` ahead) so that tests can run
the scanner where real data broke it; :func:`flat_board` is the board and :func:`chessboard_albedo`
its printed squares. :data:`LAYOUTS` names the baseline directions the tests sweep.
"""
from __future__ import annotations

import numpy as np

from geometry.errors import InputError
from rig.camera_model import PinholeModel, RigGeometry, look_at


#: Baseline directions in the camera's image plane (x to the right, y down): the projector beside the
#: camera, above it, and diagonally above and beside it.
LAYOUTS = {"beside": (1.0, 0.0), "above": (0.0, -1.0), "diagonal": (1.0, -1.0)}


def rig_at(distance_mm: float, baseline_mm: float, *, camera_size=(1280, 1024), camera_fov_mm: float | None = None,
           projector_size=(1024, 768), projector_fov_mm: float | None = None, distortion: bool = True,
           direction=(1.0, 0.0)) -> RigGeometry:
    """A camera and a projector ``baseline_mm`` apart, both aimed at a point ``distance_mm`` ahead.

    Parameters
    ----------
    distance_mm : float
        Working distance from the camera, along its optical axis.
    baseline_mm : float
        The projector's offset from the camera along ``direction``. As on a real mount it is not
        exactly along it: 2% of the baseline off to the side and 5% forward.
    camera_size, projector_size : (int, int)
    camera_fov_mm, projector_fov_mm : float, optional
        Width of each device's field of view at the working distance (default: 0.55 and 0.8 times
        the distance, a normal lens and a projector that overfills the camera's view).
    distortion : bool
        Give both lenses a mild radial distortion, as real lenses have.
    direction : (float, float)
        The baseline's direction in the camera's x-y plane (x right, y down; normalised here):
        ``(1, 0)`` beside, ``(0, -1)`` above, see :data:`LAYOUTS`.

    Returns
    -------
    RigGeometry
        With a turntable axis through the aim point, vertical in the camera's view.
    """
    d = float(distance_mm)
    cw, ch = camera_size
    pw, ph = projector_size
    cam_f = cw * d / (camera_fov_mm or 0.55 * d)
    proj_f = pw * d / (projector_fov_mm or 0.8 * d)
    cam_dist = np.array([-0.08, 0.12, 3e-4, -2e-4, -0.04]) if distortion else np.zeros(5)
    proj_dist = np.array([0.03, -0.02, 2e-4, 1e-4, 0.0]) if distortion else np.zeros(5)
    camera = PinholeModel(K=np.array([[cam_f, 0, (cw - 1) / 2 + 3.2], [0, cam_f, (ch - 1) / 2 - 4.1], [0, 0, 1]]),
                          dist=cam_dist, size=(cw, ch))
    projector = PinholeModel(K=np.array([[proj_f, 0, (pw - 1) / 2 + 1.5], [0, proj_f, 0.55 * ph], [0, 0, 1]]),
                             dist=proj_dist, size=(pw, ph))
    target = np.array([0.0, 0.0, d])
    e = np.asarray(direction, float)
    if e.shape != (2,) or not np.linalg.norm(e) > 0:
        raise InputError(f"the baseline direction must be a non-zero (x, y) pair, got {direction!r}",
                         hint="(1, 0): the projector beside the camera, (0, -1): above it")
    e = e / np.linalg.norm(e)
    b = float(baseline_mm)
    side = np.array([-e[1], e[0]])  # (0, 1) for a projector beside the camera: 2% of b upwards, as before
    centre = np.array([*(b * e - 0.02 * b * side), 0.05 * b])
    up = np.array([0.0, -1.0, 0.0])
    R = look_at(centre, target, up)
    return RigGeometry(camera, projector, R, -R @ centre, turntable_axis_point_cam=target - np.array([0, -0.1 * d, 0]),
                       turntable_axis_dir_cam=up)


def flat_board(rig: RigGeometry, distance_mm: float, width_mm: float, height_mm: float, *, tilt_deg: float = 15.0,
               cells: int = 8):
    """A flat rectangle ``distance_mm`` in front of the camera, turned ``tilt_deg`` about the
    camera's y axis, in the rig's turntable frame at angle 0 (as :class:`StructuredLightSim` takes
    its object).

    Returns
    -------
    V : (n, 3) float
        Vertices, turntable frame, mm.
    F : (m, 3) int
    plane_cam : (4,) float
        The board's plane in the camera frame, ``n . X = d`` as ``(nx, ny, nz, d)`` with ``n`` unit:
        the truth a flatness figure is measured against.
    """
    u = np.linspace(-width_mm / 2, width_mm / 2, cells + 1)
    v = np.linspace(-height_mm / 2, height_mm / 2, cells + 1)
    uu, vv = np.meshgrid(u, v)
    a = np.radians(tilt_deg)
    ex = np.array([np.cos(a), 0.0, np.sin(a)])
    ey = np.array([0.0, 1.0, 0.0])
    centre = np.array([0.0, 0.0, float(distance_mm)])
    V_cam = centre + uu.ravel()[:, None] * ex + vv.ravel()[:, None] * ey
    R_ct, t_ct = rig.cam_from_turntable(0.0)
    V = (V_cam - t_ct) @ R_ct  # X_tt = R^T (X_cam - t)
    i = np.arange(cells)
    r, c = np.meshgrid(i, i, indexing="ij")
    a0 = (r * (cells + 1) + c).ravel()
    F = np.concatenate([np.stack([a0, a0 + 1, a0 + cells + 2], 1), np.stack([a0, a0 + cells + 2, a0 + cells + 1], 1)])
    n = np.cross(ex, ey)
    return V, F.astype(np.int64), np.append(n, n @ centre)


def chessboard_albedo(rig: RigGeometry, distance_mm: float, square_mm: float, *, tilt_deg: float = 15.0,
                      dark: float = 0.08, light: float = 0.85):
    """The albedo of black and white squares printed on :func:`flat_board` (same ``distance_mm`` and
    ``tilt_deg``), a function of turntable-frame points as :class:`StructuredLightSim` takes it.

    A printed board's black reflects a few percent of the light and its white most of it; the
    squares are ``square_mm`` wide, one corner at the board's centre. Nothing steps in depth at
    their edges: only the light does.

    Returns
    -------
    albedo : callable
        ``(k, 3)`` turntable-frame points (mm) to ``(k,)`` albedo.
    """
    a = np.radians(tilt_deg)
    ex = np.array([np.cos(a), 0.0, np.sin(a)])
    ey = np.array([0.0, 1.0, 0.0])
    centre = np.array([0.0, 0.0, float(distance_mm)])
    R_ct, t_ct = rig.cam_from_turntable(0.0)

    def albedo(points_tt):
        X_cam = np.asarray(points_tt, float) @ R_ct.T + t_ct
        u = np.floor((X_cam - centre) @ ex / square_mm).astype(np.int64)
        v = np.floor((X_cam - centre) @ ey / square_mm).astype(np.int64)
        return np.where((u + v) % 2 == 0, light, dark)

    return albedo
