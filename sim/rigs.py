"""Simulated rigs at other working distances and baselines than the desktop default, and flat targets.

Real rigs are not all a desktop scanner at 400 mm: a recorded Gray-code dataset had a 1280 x 1024
camera and a 1024 x 768 projector looking at a board 3.6 m away, where one projector column is
about 10 mm of depth. :func:`rig_at` builds such a rig (camera at the origin, projector beside it,
both aimed at a point ``distance_mm`` ahead) so that tests can run the scanner where real data
broke it; :func:`flat_board` is the board.
"""
from __future__ import annotations

import numpy as np

from rig.camera_model import PinholeModel, RigGeometry, look_at


def rig_at(distance_mm: float, baseline_mm: float, *, camera_size=(1280, 1024), camera_fov_mm: float | None = None,
           projector_size=(1024, 768), projector_fov_mm: float | None = None, distortion: bool = True) -> RigGeometry:
    """A camera and a projector ``baseline_mm`` apart, both aimed at a point ``distance_mm`` ahead.

    Parameters
    ----------
    distance_mm : float
        Working distance from the camera, along its optical axis.
    baseline_mm : float
        The projector's offset along the camera's x axis (to its right).
    camera_size, projector_size : (int, int)
    camera_fov_mm, projector_fov_mm : float, optional
        Width of each device's field of view at the working distance (default: 0.55 and 0.8 times
        the distance, a normal lens and a projector that overfills the camera's view).
    distortion : bool
        Give both lenses a mild radial distortion, as real lenses have.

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
    centre = np.array([float(baseline_mm), -0.02 * float(baseline_mm), 0.05 * float(baseline_mm)])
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
