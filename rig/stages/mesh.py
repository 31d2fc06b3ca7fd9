"""The mesh stage: merge the scanned views into one surface (:func:`rig.meshing.mesh_job`)."""
from __future__ import annotations

from .stage import Stage, StageContext


def run(ctx: StageContext):
    from .. import meshing

    with ctx.staging() as (tmp, promoted):
        summary = meshing.mesh_job(tmp, target_vertices=ctx.params["target_vertices"], edge=None,
                                   closed=ctx.params.get("closed"), progress=ctx.progress)
    return summary, promoted


STAGE = Stage(
    name="mesh", state="meshing", run=run, done="meshed",
    inputs=("views", "scan.json"),
    outputs=(("mesh.ply", "merged, remeshed surface"), ("mesh.json", "topology, quality, registration")),
    params={"target_vertices": 8000, "closed": None},
)
