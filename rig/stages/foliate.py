"""The foliate stage: cut the mesh into woven strips along its conformal map (:func:`rig.foliating.foliate`)."""
from __future__ import annotations

from geometry.strips.widths import DEFAULT_MIN_WIDTH_MM

from .stage import Stage, StageContext


def run(ctx: StageContext):
    from .. import foliating

    params = ctx.params
    with ctx.staging() as (tmp, promoted):
        summary = foliating.foliate(tmp / "mesh.ply", tmp / "foliate", corners=None, strips=params["strips"],
                                    strips_v=params.get("strips_v"), width=params.get("width_mm"),
                                    size=params.get("size_mm"), progress=ctx.progress,
                                    min_width=params.get("min_width_mm", DEFAULT_MIN_WIDTH_MM),
                                    keep_largest=True)  # a stray scrap of the scan must not stop the job
    return summary, promoted


STAGE = Stage(
    name="foliate", state="foliating", run=run, done="strips made",
    inputs=("mesh.ply",),
    outputs=(("foliate/strips.json", "the strips, 3D and flattened"),
             ("foliate/conformal.obj", "conformal map (mesh with uv)"),
             ("foliate/report.json", "topology, modulus, strip figures"),
             ("foliate/strips.svg", "every flattened strip, true size"),
             ("foliate/assembly.md", "weaving guide")),
    # min_width_mm: the narrowest strip, tips apart (paper: 3 mm; 0: no minimum).
    params={"strips": 12, "strips_v": 12, "width_mm": None, "size_mm": 150.0,
            "min_width_mm": DEFAULT_MIN_WIDTH_MM},
)
