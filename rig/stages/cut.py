"""The cut stage: stream the sheets to the laser, resuming inside the G-code (:func:`rig.cutting_job.cut_job`)."""
from __future__ import annotations

from .stage import Stage, StageContext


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
    params={"port": None, "io": None, "check": False},
    planned=_planned, after_ready=True, pausable=True, resumable=True,
    start_reason="cutting the sheets",
)
