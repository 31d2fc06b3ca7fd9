"""The simulated calibration bench: the board rendered in the simulated rig, then calibrated.

:func:`calibrate_sim` runs :mod:`rig.calibrating`'s calibration on captures rendered by
:mod:`sim.board_sim` and compares the result with the simulator's truth. It is the
``"calibration_bench"`` backend called ``"sim"`` (:mod:`sim.devices`): the station's calibrate stage
and ``rig calibrate --sim`` reach it through :mod:`rig.device_registry`, so that ``rig`` never
imports ``sim``.
"""
from __future__ import annotations

import time

import numpy as np

from rig.board import Board
from rig.calibrating import (_calibrate_captures, calibrate_observations, decode_stack, observe_pose,
                             result_document, save_calibration, summary, truth_errors)
from rig.camera_model import RigGeometry, default_rig
from sim.board_sim import simulate_calibration_captures


def calibrate_sim(out_path=None, *, rng=None, poses=None, rig: RigGeometry | None = None,
                  board: Board | None = None, sequence: str = "opencv-graycode", camera_scale: float = 1.0,
                  turntable_angles_deg=(-40.0, -20.0, 0.0, 20.0, 40.0), optics=None, look=None,
                  capture_dir=None, progress=None) -> dict:
    """Run the whole calibration on the simulated rig, and compare with the simulator's truth.

    Parameters
    ----------
    out_path : path, optional
        Where to write the CALIB JSON.
    rng : numpy.random.Generator, optional
    poses : list of (R, t), optional
        Free board poses (``X_cam = R @ X_board + t``); default :func:`sim.board_sim.default_free_poses`.
    rig : RigGeometry, optional
        The true rig (default :func:`rig.camera_model.default_rig`).
    board : Board, optional
        Default: a 9x7-corner chessboard of 15 mm squares.
    sequence : {"opencv-graycode", "phase"}
    camera_scale : float
        Render a smaller camera image (e.g. 0.5) for speed; the truth is scaled alike.
    turntable_angles_deg : sequence of float
        Angles of the views with the board standing on the turntable (empty: no turntable).
    capture_dir : path, optional
        Also write every pose as a capture folder (``capture_NN``, ``turntable_NN``) in the real
        captures' layout, and calibrate from those files.

    Returns
    -------
    dict
        The summary of :func:`calibrate_captures` plus ``truth_errors`` (the recovered parameters
        against the simulator's truth).
    """
    rng = np.random.default_rng() if rng is None else rng
    truth_rig = rig if rig is not None else default_rig()
    if camera_scale != 1.0:
        truth_rig = truth_rig.scaled(camera_scale)
    board = board if board is not None else Board("chessboard", (9, 7), 15.0)
    t0 = time.perf_counter()
    report = progress or (lambda f, m: None)
    sim = simulate_calibration_captures(truth_rig, board, rng=rng, poses=poses, sequence=sequence,
                                        turntable_angles_deg=turntable_angles_deg, optics=optics, look=look,
                                        out_dir=capture_dir, progress=lambda f, m: report(0.5 * f, m))
    t_render = time.perf_counter() - t0
    if capture_dir is not None:
        out, result = _calibrate_captures(
            sim["capture_dirs"], sequence=sequence, projector_size=truth_rig.projector.size, board=board,
            board_corners=board.corners, square=board.square, out_path=out_path, turntable_dirs=sim["turntable_dirs"],
            turntable_angles=list(turntable_angles_deg) if sim["turntable_dirs"] else None, board_margin=None,
            white_threshold=5.0, black_threshold=10.0, proj_k3=False, progress=lambda f, m: report(0.5 + 0.5 * f, m))
    else:
        observations, problems = [], []
        for n, view in enumerate(sim["views"]):
            report(0.5 + 0.25 * n / len(sim["views"]), f"decoding {view['name']}")
            texture, column, row, valid, discrete = decode_stack(view["images"], sim["spec"])
            obs = observe_pose(view["name"], texture, column, row, valid, board, discrete=discrete,
                               group=view["group"], angle=view["angle"])
            if obs is None:
                problems.append(f"{view['name']}: the board was not found")
                continue
            observations.append(obs)
        t1 = time.perf_counter()
        result = calibrate_observations(observations, board, truth_rig.camera.size, truth_rig.projector.size,
                                        progress=lambda f, m: report(0.5 + 0.5 * f, m))
        timings = {"calibrate": round(time.perf_counter() - t1, 3)}
        if out_path is not None:
            doc = result_document(result, board=board, sequence=sequence, observations=observations,
                                  extra={"simulated": True, "poses_skipped": problems})
            save_calibration(out_path, doc)
        out = summary(result, observations, problems, out_path, timings)
    out["timings_s"]["render"] = round(t_render, 3)
    out["truth_errors"] = truth_errors(result, truth_rig)
    report(1.0, "simulated calibration done")
    return out
