"""What a stage declares (:class:`Stage`) and what it is handed when it runs (:class:`StageContext`).

A stage module holds one :class:`Stage`, named after its command: the name is also the job
record's name and the module's name, and the station's state while it runs is ``state``. The stage
declares what it reads and writes and which job parameters it depends on; its ``run`` does the
work by calling the algorithm modules with the devices the station built for it.

This module imports nothing of the station, so the state machine and the job store can build
their tables from the stages without a circle.
"""
from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: A parameter the job gives (from the object, the station configuration), with no default.
REQUIRED = object()

#: A stage runs in ``JOB/.stage-NAME``, its inputs linked in (:func:`staging_dir`): the station's
#: own business, which no message to a person names (:func:`job_paths`).
STAGING_PREFIX = ".stage-"


def staging_dir(job_dir, stage: str) -> Path:
    """The staging folder of ``stage`` in the job folder ``job_dir``."""
    return Path(job_dir) / f"{STAGING_PREFIX}{stage}"


def job_paths(text: str, job_dir) -> str:
    """``text`` with every path into a staging folder of ``job_dir`` made the job's own.

    A stage reads its inputs through links in its staging folder and writes its outputs there
    before they are moved into the job folder, so ``JOB/.stage-layout/foliate/strips.json`` is
    ``JOB/foliate/strips.json`` and ``JOB/.stage-mesh`` is ``JOB``. Both the job folder as given
    and as resolved are recognised.
    """
    if not text:
        return text
    for folder in dict.fromkeys((str(Path(job_dir)), str(Path(job_dir).resolve()))):
        staged = re.escape(folder + os.sep + STAGING_PREFIX) + r"[\w-]+"
        text = re.sub(staged + r"(?![\w-])", lambda m: folder, text)
    return text


@dataclasses.dataclass(frozen=True)
class Stage:
    """One stage of a job.

    Attributes
    ----------
    name : str
        The command (``rig NAME``), the module (``rig/stages/NAME.py``) and the job record.
    state : str
        The station's state while the stage runs (``meshing``).
    run : callable(StageContext) -> (dict, list of str)
        Does the work; returns the summary and the artifacts it wrote (paths in the job folder).
    done : str
        The reason of the move out of ``state`` when the stage finished (``meshed``).
    inputs : tuple of str
        What it reads from the job folder (linked into its staging folder).
    outputs : tuple of (str, str)
        What it writes: (path in the job folder, what it is), for the job summary.
    params : tuple of rig.stages.param.Param
        The job parameters it depends on (a change re-runs it), declared: name, type, default
        (:data:`REQUIRED`: the job sets it), range, flag. A parameter two stages depend on is
        declared once and named by both.
    planned : callable(params) -> bool
        Whether a job with these parameters runs the stage.
    recorded : callable(dict) -> dict, optional
        Edits the parameters recorded with a run (and compared on the next).
    after_ready : bool
        The stage starts from ``ready_to_cut`` (the sheets are made) rather than from the
        stage before it.
    pausable : bool
        The stage can be held (``paused``) and resumed.
    resumable : bool
        An interrupted run keeps its record and goes on from where it stopped (the cut resumes
        inside its G-code) instead of starting over.
    start_reason : str, optional
        The reason recorded when the stage starts (default: ``"NAME: run"``).
    """

    name: str
    state: str
    run: Callable[["StageContext"], tuple[dict, list[str]]]
    done: str
    inputs: tuple[str, ...] = ()
    outputs: tuple[tuple[str, str], ...] = ()
    params: tuple = ()
    planned: Callable[[dict], bool] = lambda params: True
    recorded: Callable[[dict], dict] | None = None
    after_ready: bool = False
    pausable: bool = False
    resumable: bool = False
    start_reason: str | None = None

    @property
    def defaults(self) -> dict:
        """The parameters' names and defaults, in their order (those kept inside another, such
        as ``scan_options``, are that one's)."""
        return {p.name: p.default for p in self.params if p.within is None}


@dataclasses.dataclass
class StageContext:
    """What the station hands a running stage.

    Attributes
    ----------
    job : rig.jobstore.Job
    params : dict
        The job's parameters.
    devices : rig.device_set.DeviceSet
        The station's devices (simulated or real, as its configuration names them).
    config : rig.config.StationConfig
    progress : callable(fraction, message)
    say : callable(str)
        A message for the operator.
    rng : numpy.random.Generator
        The stage's own random stream (from the job's seed and the stage).
    staging : callable() -> context manager of (Path, list of str)
        A fresh staging folder with the inputs linked in; what the stage leaves in it is moved
        into the job folder when the block ends without an error.
    interrupted : str, optional
        The state a process that died left the job in (None: it did not die).
    listeners : list of callable(event)
        The station's subscribers to what happens inside a stage (the cut's typed events,
        :mod:`fabricate.cut_events`).
    """

    job: Any
    params: dict
    devices: Any
    config: Any
    progress: Callable[[float, str], None]
    say: Callable[[str], None]
    rng: Any
    staging: Callable[[], Any]
    interrupted: Any = None
    listeners: list = dataclasses.field(default_factory=list)

    @property
    def dir(self) -> Path:
        return self.job.dir
