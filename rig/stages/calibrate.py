"""The calibrate stage: calibrate the station's rig from board captures it renders or takes.

Only a simulated station calibrates as a job's stage: its bench renders the board captures and
knows the truth to compare with. A real rig is calibrated once with ``rig calibrate --captures``
and the file named in the station configuration.
"""
from __future__ import annotations

from .stage import Stage, StageContext


def run(ctx: StageContext):
    bench = ctx.devices.calibration_bench()
    with ctx.staging() as (tmp, promoted):
        summary = bench.calibrate(tmp / "calibration.json", rng=ctx.rng,
                                  camera_scale=float(ctx.params.get("camera_scale", 1.0)),
                                  progress=ctx.progress)
    return summary, promoted


def _planned(params: dict) -> bool:
    # a real station has its calibration file; a simulated one may scan with its truth
    return params.get("sim", True) and params.get("sim_calibration", "calibrate") == "calibrate"


STAGE = Stage(
    name="calibrate", state="calibrating", run=run, done="calibrated",
    outputs=(("calibration.json", "camera, projector and turntable calibration"),),
    # sim_calibration: with --sim, "calibrate" runs the simulated calibration as the job's first
    # stage; "truth" scans with the simulator's true geometry (a perfect calibration; quick tests).
    # camera_scale shrinks the simulated camera image (1 = the default rig's 1280 x 1024).
    params={"sim": True, "seed": 0, "calibration": None, "sim_calibration": "calibrate",
            "camera_scale": 1.0},
    planned=_planned,
)
