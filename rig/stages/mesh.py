"""The mesh stage: merge the scanned views into one surface (:func:`rig.meshing.mesh_job`)."""
from __future__ import annotations

from .param import Param
from .stage import Stage, StageContext

TARGET_VERTICES = Param("target_vertices", int, 8000, "vertices of the merged mesh (handed to the conformal map)",
                        flag="--target-vertices", metavar="N", low=100, high=1_000_000, config="target_vertices")
CLOSED = Param("closed", bool, None, "close the merged surface (true), leave unseen regions open (false), or "
               "decide by hole size (null)", optional=True,
               switches=(("--closed", True, "close the merged surface (the unseen underside is filled in)"),
                         ("--open", False, "leave unseen regions open (default: decided by hole size)")))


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
    params=(TARGET_VERTICES, CLOSED),
)
