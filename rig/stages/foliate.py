"""The foliate stage: cut the mesh into woven strips along its conformal map (:func:`rig.foliating.foliate`)."""
from __future__ import annotations

from .stage import Stage, StageContext


def run(ctx: StageContext):
    from .. import foliating

    params = ctx.params
    with ctx.staging() as (tmp, promoted):
        summary = foliating.foliate(tmp / "mesh.ply", tmp / "foliate", corners=None, strips=params["strips"],
                                    strips_v=params.get("strips_v"), width=params.get("width_mm"),
                                    size=params.get("size_mm"), progress=ctx.progress,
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
    params={"strips": 12, "strips_v": 12, "width_mm": None, "size_mm": 150.0},
)
