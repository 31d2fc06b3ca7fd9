"""The calibrate stage: calibrate the station's rig from board captures it renders or takes.

Only a simulated station calibrates as a job's stage: its bench renders the board captures and
knows the truth to compare with. A real rig is calibrated once with ``rig calibrate --captures``
and the file named in the station configuration.
"""
from __future__ import annotations

from .param import Param
from .stage import Stage, StageContext

#: Set by the station from ``--sim`` (simulated devices), not by the job's creator.
SIM = Param("sim", bool, True, "the station's devices are simulated (rig run --sim)", settable=False)
SEED = Param("seed", int, 0, "random seed of the simulators", flag="--seed", metavar="N", low=0)
CALIBRATION = Param("calibration", str, None, "the rig's calibration file (default: [calibration] file of "
                    "the configuration; with --sim none: the job calibrates)", optional=True)
# "calibrate" runs the simulated calibration as the job's first stage; "truth" scans with the
# simulator's true geometry (a perfect calibration; quick tests).
SIM_CALIBRATION = Param("sim_calibration", str, "calibrate",
                        "with --sim: calibrate the simulated rig first, or scan with its true geometry",
                        choices=("calibrate", "truth"),
                        switches=(("--no-calibrate", "truth", "with --sim: scan with the simulator's true "
                                                              "geometry instead of calibrating first"),))
# 1 is the default rig's 1280 x 1024; at most 1 (a larger image than the rig's is no rig).
CAMERA_SCALE = Param("camera_scale", float, 1.0, "with --sim: shrink the simulated camera image by F "
                     "(e.g. 0.5)", flag="--camera-scale", metavar="F", low=0.0, low_open=True, high=1.0)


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
    params=(SIM, SEED, CALIBRATION, SIM_CALIBRATION, CAMERA_SCALE),
    planned=_planned,
)
