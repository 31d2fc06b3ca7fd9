"""The stage registry: the stages of a job, in the order they run.

Each stage lives in its own module named after its command (``rig/stages/mesh.py`` is ``rig
mesh``, the ``mesh`` record of a job, and the ``meshing`` state), and declares itself as a
:class:`~rig.stages.stage.Stage`. The state machine, the job store, the station and the console
read :data:`STAGES`; none keeps its own list. Adding a stage is a new module and one line here.

The position in :data:`STAGES` also seeds the stage's random stream (``[seed, index]``): a stage
added in the middle changes the simulated captures of the stages after it.
"""
from __future__ import annotations

from . import calibrate, cut, foliate, layout, mesh, scan
from .stage import REQUIRED, Stage, StageContext

#: Every stage, in pipeline order.
STAGES: tuple[Stage, ...] = (
    calibrate.STAGE,
    scan.STAGE,
    mesh.STAGE,
    foliate.STAGE,
    layout.STAGE,
    cut.STAGE,
)

#: The stages' names, in order (what ``rig resume --from`` takes and the job store records).
STAGE_NAMES: tuple[str, ...] = tuple(s.name for s in STAGES)

#: States that older jobs recorded under another name, and the name they have now.
RENAMED_STATES = {"merging": "meshing"}

__all__ = ["REQUIRED", "RENAMED_STATES", "STAGES", "STAGE_NAMES", "Stage", "StageContext", "stage"]


def stage(name: str) -> Stage:
    """The stage called ``name``; InputError naming the stages when there is none."""
    for s in STAGES:
        if s.name == name:
            return s
    from geometry.errors import InputError

    raise InputError(f"unknown stage {name!r}", hint="stages: " + ", ".join(STAGE_NAMES))
