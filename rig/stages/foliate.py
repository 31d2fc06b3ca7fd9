"""The foliate stage: cut the mesh into woven strips along its conformal map (:func:`rig.foliating.foliate`)."""
from __future__ import annotations

from geometry.strips.widths import DEFAULT_MIN_WIDTH_MM, SPREAD_TARGET

from .param import Param, work_args
from .stage import Stage, StageContext

STRIPS = Param("strips", int, 12, "horizontal strips", flag="--strips", metavar="N", low=0, low_open=True, high=1000,
               config="strips")
STRIPS_V = Param("strips_v", int, 12, "vertical strips", flag="--strips-v", metavar="M", low=0, low_open=True, high=1000,
                 config="strips_v")
WIDTH_MM = Param("width_mm", float, None, "target strip width (instead of counts)", flag="--width", metavar="MM",
                 low=0.0, low_open=True, unit="mm", optional=True, arg="width")
SIZE_MM = Param("size_mm", float, 150.0, "longest side of the woven object", flag="--size", metavar="MM",
                low=0.0, low_open=True, unit="mm", config="size_mm", arg="size")
MIN_WIDTH_MM = Param("min_width_mm", float, DEFAULT_MIN_WIDTH_MM,
                     "no strip narrower, tips apart: where strips crowd, two end side by side and the strips "
                     "beside them widen (3 mm for paper; 0: no minimum)",
                     flag="--min-width", metavar="MM", low=0.0, unit="mm", arg="min_width")
# The figures in the help, at 24 strips per family, 200 mm and 3 mm: the Kitten's spread xfail in
# tests/geometry/strips/test_build_weavable.py (the Bimba and the Sophie face pass at 3 there); the
# dumbbell as bench/strips.py --levers builds it, measured: 2.7, 3.7 without. Update them with the
# regrouping.
EVEN_WIDTHS = Param("even_widths", float, SPREAD_TARGET,
                    "with a minimum width, regroup the strips for even widths too: a family's widest strips "
                    "(95th percentile) at most RATIO times its narrowest (5th); a family the asked count "
                    "cannot even gets twice the cut lines, its strips split where wide and regrouped in fours "
                    "elsewhere (the report's notes say so). At 3: within 3 times on the Kitten (2.5), the Bimba, "
                    "the Sophie face and a dumbbell (7.5 on the Kitten without), at the cost of more junctions "
                    "and, where the count cannot be evened, twice the cut lines; 0: off",
                    flag="--even-widths", metavar="RATIO", low=1.0, off=0.0,
                    allowed="a ratio of at least 1 (the widest strips at most that many times the narrowest), "
                            "or 0 for off")


def run(ctx: StageContext):
    from .. import foliating

    params = ctx.params
    with ctx.staging() as (tmp, promoted):
        summary = foliating.foliate(tmp / "mesh.ply", tmp / "foliate", corners=None, progress=ctx.progress,
                                    **work_args(params, STAGE.params),  # strips=, min_width=, ...
                                    keep_largest=True)  # a stray scrap of the scan must not stop the job
    return summary, promoted


def _recorded(values: dict) -> dict:
    if values["even_widths"] == EVEN_WIDTHS.default:
        # even_widths came after the first jobs: the default records nothing, so the strips of a job
        # foliated before it stay complete (a resumed cut is not thrown away for a new parameter)
        del values["even_widths"]
    return values


STAGE = Stage(
    name="foliate", state="foliating", run=run, done="strips made",
    inputs=("mesh.ply",),
    outputs=(("foliate/strips.json", "the strips, 3D and flattened"),
             ("foliate/conformal.obj", "conformal map (mesh with uv)"),
             ("foliate/report.json", "topology, modulus, strip figures"),
             ("foliate/strips.svg", "every flattened strip, true size"),
             ("foliate/assembly.md", "weaving guide")),
    params=(STRIPS, STRIPS_V, WIDTH_MM, SIZE_MM, MIN_WIDTH_MM, EVEN_WIDTHS),
    recorded=_recorded,
)
