"""The layout stage: nest the flattened strips on sheets and write their files (:func:`fabricate.layout.layout_job`)."""
from __future__ import annotations

from .stage import Stage, StageContext

PARAMS = {"sheet": "600x400", "margin": 5.0, "spacing": 3.0, "material": "card", "paper": None,
          "nest": "fast", "nest_seconds": 60.0}


def run(ctx: StageContext):
    from fabricate import layout

    params = ctx.params
    with ctx.staging() as (tmp, promoted):
        summary = layout.layout_job(tmp / "foliate" / "strips.json", tmp / "sheets",
                                    sheet=params["sheet"], margin=params["margin"],
                                    spacing=params["spacing"], material=params["material"],
                                    paper=params.get("paper") or "a4", job_name=ctx.job.id,
                                    nest=params.get("nest", PARAMS["nest"]),
                                    nest_seconds=params.get("nest_seconds", PARAMS["nest_seconds"]),
                                    progress=ctx.progress)
    return summary, promoted


def _recorded(values: dict) -> dict:
    if values["nest"] == "fast":
        # the nesting options came after the first jobs: a fast layout records neither, so the
        # layouts of older jobs stay complete, and the time only matters to a thorough nesting
        del values["nest"], values["nest_seconds"]
    return values


STAGE = Stage(
    name="layout", state="laying_out", run=run, done="sheets made",
    inputs=("foliate",),
    outputs=(("sheets", "sheets: SVG, DXF, PDF, G-code"),),
    params=PARAMS, recorded=_recorded,
)
