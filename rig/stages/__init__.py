"""The stage registry: the stages of a job, in the order they run.

Each stage lives in its own module named after its command (``rig/stages/mesh.py`` is ``rig
mesh``, the ``mesh`` record of a job, and the ``meshing`` state), and declares itself as a
:class:`~rig.stages.stage.Stage`. The state machine, the job store, the station and the console
read :data:`STAGES`; none keeps its own list. Adding a stage is a new module and one line here.

The position in :data:`STAGES` also seeds the stage's random stream (``[seed, index]``): a stage
added in the middle changes the simulated captures of the stages after it.
"""
from __future__ import annotations

from . import calibrate, cut, foliate, job, layout, mesh, scan
from .param import Param, ParamError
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

__all__ = ["PARAMS", "WEB_PARAMS", "REQUIRED", "RENAMED_STATES", "STAGES", "STAGE_NAMES", "Param", "ParamError", "Stage",
           "StageContext", "param", "stage"]


def _declared() -> tuple[Param, ...]:
    """Every job parameter, each declared once: the job's own, the stages' (a parameter two stages
    depend on is the same declaration in both), then the presets."""
    seen: dict[str, Param] = {}
    for p in (*job.PARAMS, *(p for s in STAGES for p in s.params), *job.PRESETS):
        for name in p.names:
            other = seen.get(name)
            if other is not None and other is not p:
                raise RuntimeError(f"job parameter {name!r} is declared twice")  # a registry bug
            seen[name] = p
    return tuple(dict.fromkeys(seen.values()))


#: Every job parameter's declaration (:class:`~rig.stages.param.Param`), in order.
PARAMS: tuple[Param, ...] = _declared()
_BY_NAME = {name: p for p in PARAMS for name in p.names}
#: Those the web API's ``POST /api/jobs`` takes in ``params`` (docs/WEB.md lists them).
WEB_PARAMS: tuple[Param, ...] = tuple(p for p in PARAMS if p.settable and p.web)


def param(name: str) -> Param:
    """The declaration of the job parameter ``name`` (or an alias); ParamError naming the
    parameters when there is none."""
    try:
        return _BY_NAME[name]
    except (KeyError, TypeError):
        raise ParamError(f"unknown job parameter {name!r}",
                         hint="the job parameters: " + ", ".join(p.name for p in PARAMS if p.settable)) from None


def stage(name: str) -> Stage:
    """The stage called ``name``; InputError naming the stages when there is none."""
    for s in STAGES:
        if s.name == name:
            return s
    from geometry.errors import InputError

    raise InputError(f"unknown stage {name!r}", hint="stages: " + ", ".join(STAGE_NAMES))
