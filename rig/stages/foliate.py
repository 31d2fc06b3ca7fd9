"""The foliate stage: cut the mesh into woven strips along its conformal map (:func:`rig.foliating.foliate`)."""
from __future__ import annotations

from geometry.strips.widths import DEFAULT_MIN_WIDTH_MM, SPREAD_TARGET

from .stage import Stage, StageContext


def run(ctx: StageContext):
    from .. import foliating

    params = ctx.params
    with ctx.staging() as (tmp, promoted):
        summary = foliating.foliate(tmp / "mesh.ply", tmp / "foliate", corners=None, strips=params["strips"],
                                    strips_v=params.get("strips_v"), width=params.get("width_mm"),
                                    size=params.get("size_mm"), progress=ctx.progress,
                                    min_width=params.get("min_width_mm", DEFAULT_MIN_WIDTH_MM),
                                    # a job made before this option has none: it gets the default
                                    even_widths=params.get("even_widths", SPREAD_TARGET),
                                    keep_largest=True)  # a stray scrap of the scan must not stop the job
    return summary, promoted


def _recorded(values: dict) -> dict:
    if values["even_widths"] == SPREAD_TARGET:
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
    # min_width_mm: the narrowest strip, tips apart (paper: 3 mm; 0: no minimum).
    # even_widths: with a minimum width, a family's widest strips (p95) at most this many times its
    # narrowest (p5), with twice the cut lines where the asked count cannot get there (3; 0: off).
    params={"strips": 12, "strips_v": 12, "width_mm": None, "size_mm": 150.0,
            "min_width_mm": DEFAULT_MIN_WIDTH_MM, "even_widths": SPREAD_TARGET},
    recorded=_recorded,
)
