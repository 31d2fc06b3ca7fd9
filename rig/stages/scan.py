"""The scan stage: structured-light views of the object on the turntable (:func:`rig.scanning.scan_job`)."""
from __future__ import annotations

from pathlib import Path

from geometry.errors import InputError

from ..scanning import SEQUENCES
from .calibrate import CAMERA_SCALE, SEED, SIM, SIM_CALIBRATION
from .param import Param
from .stage import REQUIRED, Stage, StageContext

OBJECT = Param("object", str, REQUIRED, "the object's mesh (rig run --object)", settable=False)
OBJECT_SHA256 = Param("object_sha256", str, REQUIRED, "the object mesh's checksum", settable=False)
VIEWS = Param("views", int, 8, "turntable positions to scan", flag="--views", metavar="K", low=1, high=360,
              config="views")
#: The scan's own options, as :func:`rig.scanning.scan_job` takes them; set through the declared
#: parameters below (``within="scan_options"``), which it holds when they are not the default. As a
#: job parameter it is the old name of those: its keys are theirs (or their ``arg``).
SCAN_OPTIONS = Param("scan_options", dict, {}, "the scan's options: an object of sequence, steps, cycles "
                     "and gamma (the older name of those parameters)")
SEQUENCE = Param("sequence", str, "phase",
                 "the pattern sequence projected, or held by the recording: phase (ours, multi-frequency phase "
                 "shifting, vertical fringes; with rows horizontal ones too), phase-rows (the same with horizontal "
                 "fringes only, for a projector above or below the camera), graycode (OpenCV's layout with rows, "
                 "then white and black), graycode-columns (the same without rows), slmaster (SLMaster's "
                 "SinusCompleGrayCode)", flag="--sequence",
                 flag_aliases=("--patterns",), choices=SEQUENCES, arg="patterns", within="scan_options",
                 aliases=("patterns",))
STEPS = Param("steps", int, None, "phase steps per frequency (default 4, or 12 for slmaster)", flag="--steps",
              metavar="N", low=3, high=64, optional=True, within="scan_options")
CYCLES = Param("cycles", int, 32, "fringe periods of the slmaster sequence over the projector's width",
               flag="--cycles", metavar="C", low=2, high=256, within="scan_options",
               check=lambda c: None if c & (c - 1) == 0 else "not a power of two",
               allowed="a power of two from 2 to 256")
GAMMA = Param("gamma", float, "auto", "projector gamma to pre-correct the patterns for, or 'auto' to "
              "measure it first", flag="--gamma", metavar="G", low=0.0, low_open=True, high=10.0, off="auto",
              within="scan_options")


def run(ctx: StageContext):
    from .. import scanning

    params = ctx.params
    calibration = _calibration_path(ctx)
    options = dict(params.get("scan_options") or {})
    if calibration is None and params.get("camera_scale", 1.0) != 1.0:
        options["camera_scale"] = float(params["camera_scale"])  # a calibration brings its own size
    devices = ctx.devices.scan_devices(params["object"], calibration=calibration, rng=ctx.rng, **options)
    with ctx.staging() as (tmp, promoted):
        summary = scanning.scan_job(tmp, params["object"], views=params["views"], calibration=calibration,
                                    sim=ctx.devices.simulated, rng=ctx.rng, progress=ctx.progress,
                                    **devices, **options)
    return summary, promoted


def _calibration_path(ctx: StageContext) -> Path | None:
    params = ctx.params
    if ctx.devices.simulated:
        if params.get("sim_calibration", "calibrate") == "truth":
            return None
        return ctx.dir / "calibration.json"
    path = Path(params["calibration"])
    if not path.is_file():
        raise InputError("calibration file not found", path=path,
                         hint="run `rig calibrate` or fix [calibration] file in the station configuration")
    return path


STAGE = Stage(
    name="scan", state="scanning", run=run, done="scanned",
    inputs=("calibration.json",),
    outputs=(("views", "decoded views and point clouds"), ("scan.json", "per-view figures")),
    params=(SIM, SEED, OBJECT, OBJECT_SHA256, VIEWS, SIM_CALIBRATION, CAMERA_SCALE, SCAN_OPTIONS,
            SEQUENCE, STEPS, CYCLES, GAMMA),
)
