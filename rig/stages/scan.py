"""The scan stage: structured-light views of the object on the turntable (:func:`rig.scanning.scan_job`)."""
from __future__ import annotations

from pathlib import Path

from geometry.errors import InputError

from .stage import REQUIRED, Stage, StageContext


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
    params={"sim": True, "seed": 0, "object": REQUIRED, "object_sha256": REQUIRED, "views": 8,
            "sim_calibration": "calibrate", "camera_scale": 1.0, "scan_options": {}},
)
