"""The cut stage: stream the sheets to the laser, resuming inside the G-code (:func:`rig.cutting_job.cut_job`)."""
from __future__ import annotations

from .param import Param
from .stage import Stage, StageContext

# The station's machine: the web console sets them from its own (web=False).
PORT = Param("port", str, None, "GRBL controller (pyserial URL); with --sim and no --port (or --port sim) an "
             "emulator is started", flag="--port", metavar="URL", optional=True, web=False)
IO = Param("io", str, None, "station I/O (Modbus HOST:PORT; default: [devices] modbus_host)", optional=True,
           web=False)
CHECK = Param("check", bool, False, "run the G-code in GRBL's check mode ($C) first",
              switches=(("--check", True, "run the G-code in GRBL's check mode ($C) first"),))


def run(ctx: StageContext):
    from ..cutting_job import cut_job

    summary = cut_job(ctx.job, ctx.params, ctx.config, devices=ctx.devices, progress=ctx.progress,
                      say=ctx.say, interrupted=ctx.interrupted, listeners=ctx.listeners)
    return summary, ["cut.json"]


def _planned(params: dict) -> bool:
    return bool(params.get("cut", True)) and not params.get("paper")


STAGE = Stage(
    name="cut", state="cutting", run=run, done="all sheets cut",
    outputs=(("cut.json", "stream record"),),
    params=(PORT, IO, CHECK),
    planned=_planned, after_ready=True, pausable=True, resumable=True,
    start_reason="cutting the sheets",
)
