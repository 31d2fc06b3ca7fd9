"""The layout stage: nest the flattened strips on sheets and write their files (:func:`fabricate.layout.layout_job`)."""
from __future__ import annotations

import re

from .param import Param
from .stage import Stage, StageContext

_SIZE = re.compile(r"\s*(\d+(?:\.\d*)?)\s*[xX*]\s*(\d+(?:\.\d*)?)\s*(?:mm)?\s*")  # fabricate.layout.parse_sheet's


def _sheet_size(text: str) -> str | None:
    m = _SIZE.fullmatch(text)
    return None if m and float(m.group(1)) > 0 and float(m.group(2)) > 0 else "not WIDTHxHEIGHT"


# The sheet and the material are set through their presets (rig.stages.job: sheet_preset,
# material_preset, `rig run --sheet`, `--material`), which give these four.
SHEET = Param("sheet", str, "600x400", "sheet size in mm (set by the sheet preset)", check=_sheet_size,
              allowed="WIDTHxHEIGHT in mm, such as 600x400")
MARGIN = Param("margin", float, 5.0, "margin of the sheet (set by the sheet preset)", low=0.0, unit="mm")
SPACING = Param("spacing", float, 3.0, "space between strips (set by the sheet preset)", low=0.0, unit="mm")
MATERIAL = Param("material", str, "card", "the laser preset (set by the material preset)",
                 check=lambda m: None if m.strip() else "empty", allowed="a material preset's laser preset")
PAPER = Param("paper", str, None, "print the sheets on paper: no laser cut", flag="--paper",
              choices=("a4", "letter"), optional=True)
NEST = Param("nest", str, "fast", "fast: the station's own nesting, seconds; thorough: then sparrow's search "
             "for fewer sheets or less of the last one (up to two runs of nest_seconds), keeping the better",
             flag="--nest", choices=("fast", "thorough"))
NEST_SECONDS = Param("nest_seconds", float, 60.0, "time for each run of the thorough nesting", flag="--nest-seconds",
                     metavar="S", low=0.0, low_open=True, high=3600.0, unit="s")
PARAMS = (SHEET, MARGIN, SPACING, MATERIAL, PAPER, NEST, NEST_SECONDS)


def run(ctx: StageContext):
    from fabricate import layout

    params = ctx.params
    with ctx.staging() as (tmp, promoted):
        summary = layout.layout_job(tmp / "foliate" / "strips.json", tmp / "sheets",
                                    sheet=params["sheet"], margin=params["margin"],
                                    spacing=params["spacing"], material=params["material"],
                                    paper=params.get("paper") or "a4", job_name=ctx.job.id,
                                    nest=params.get("nest", NEST.default),
                                    nest_seconds=params.get("nest_seconds", NEST_SECONDS.default),
                                    progress=ctx.progress)
    return summary, promoted


def _recorded(values: dict) -> dict:
    if values["nest"] == NEST.default:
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
