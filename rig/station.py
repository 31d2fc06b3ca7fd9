"""The station coordinator: does the work of each stage, then moves the job's state.

One job runs calibrate -> scan -> mesh -> foliate -> layout -> cut. For each stage the coordinator
records that it started (with its parameters), calls the stage function (docs/CONTRACTS.md) on a
staging folder, moves the outputs into the job folder by rename, records the artifacts' checksums
and the timings, and only then moves the state machine. A stage killed half-way therefore leaves
its old outputs (or none) and a record that says it did not finish.

Resuming (after a crash, an abort, a fault and its reset, or with changed parameters) skips every
stage whose record says done with the same parameters and whose artifacts still match their
checksums; the first stage that fails that test, and every stage after it, runs again. A cut
resumes inside its G-code: see :mod:`rig.cutting_job`.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import logging
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import numpy as np

from geometry.errors import InputError, JobStateError, LeafweaveError

from .config import StationConfig
from .device_set import DeviceSet
from .jobstore import Job, JobStore
from .progress import ProgressReporter
from .stages import PARAMS, REQUIRED, STAGE_NAMES, STAGES, ParamError, Stage, StageContext, param
from .stages.job import MATERIAL_PRESET, SHEET_PRESET
from .stages.scan import SCAN_OPTIONS
from .stages import stage as _stage
from .stages.stage import job_paths, staging_dir
from .state_machine import WORKING_STATES, State

log = logging.getLogger(__name__)

def _defaults() -> dict:
    defaults = {}
    for p in PARAMS:
        if p.stored and p.within is None and p.default is not REQUIRED:
            defaults[p.name] = p.default
    return defaults


#: Every job parameter kept in a job, with its default (the declarations of :data:`rig.stages.PARAMS`).
DEFAULTS = _defaults()


def check_params(given: dict) -> dict:
    """The job parameters ``given`` (names or aliases; None: the default), each checked by its
    declaration, under their names. A parameter kept inside another (``sequence`` inside
    ``scan_options``) is given as ``{"scan_options": {"patterns": ...}}``, and only when it is not
    its default; ``scan_options`` itself is read as the parameters it holds.

    Raises ParamError (exit 2, 400 on the web) naming the parameter, the value and what is allowed.
    """
    flat: dict = {}
    inner: dict = {}  # declaration kept inside another -> value
    for key, value in given.items():
        if value is None:
            continue
        p = param(key)
        if not p.settable:
            raise ParamError(f"job parameter {key!r} is set by the station, not by the job")
        if p is SCAN_OPTIONS:
            for q, v in _scan_options(value):
                _put(inner, q, q.name, v)
        elif p.within is not None:
            _put(inner, p, p.name, p.validate(value))
        else:
            _put(flat, p.name, p.name, p.validate(value))
    for q, value in inner.items():
        if value != q.default:
            flat.setdefault(q.within, {})[q.arg or q.name] = value
    return flat


_WITHIN = tuple(p for p in PARAMS if p.within is not None)
_WITHIN_BY_NAME = {name: p for p in _WITHIN for name in (*p.names, p.arg) if name}


def _scan_options(value):
    """The declared parameters a ``scan_options`` object holds (by their names or ``arg``), checked."""
    if not isinstance(value, dict):
        raise ParamError(f"job parameter scan_options = {value!r} is not allowed: it must be an object of "
                         + ", ".join(q.name for q in _WITHIN))
    for key, v in value.items():
        q = _WITHIN_BY_NAME.get(key)
        if q is None:
            raise ParamError(f"scan_options has no option {key!r}",
                             hint="its options: " + ", ".join(q.name for q in _WITHIN))
        if v is not None:
            yield q, q.validate(v)


def _put(values: dict, key, name: str, value) -> None:
    if values.setdefault(key, value) != value:
        raise ParamError(f"job parameter {name} is given twice, as {values[key]!r} and {value!r}")


def job_params(config: StationConfig, *, object_path, sim: bool = True, **overrides) -> dict:
    """The parameters of a new job: the declarations' defaults, the station's from ``config``,
    then ``overrides`` (names or aliases of :data:`rig.stages.PARAMS`).

    ``None`` in ``overrides`` means "use the default". Every value is checked here, and the object
    mesh too, so a bad value or a wrong path is an InputError before any job folder exists.
    """
    given = check_params(overrides)
    object_path = Path(object_path).resolve()
    if not object_path.is_file():
        raise InputError("object mesh not found", path=object_path,
                         hint="give --object a PLY, OBJ, OFF or STL file")
    job = config.job
    sheet = config.sheet(_preset(config.sheets, SHEET_PRESET, given.pop("sheet_preset", None)))
    params = dict(DEFAULTS)
    params.update({p.name: job[p.config] for p in PARAMS if p.config and p.stored})
    params.update(sheet=sheet.size, margin=sheet.margin, spacing=sheet.spacing,
                  material=config.material(_preset(config.materials, MATERIAL_PRESET,
                                                   given.pop("material_preset", None))))
    for key, value in given.items():
        params[key] = {**params[key], **value} if isinstance(value, dict) else value
    params.update(object=str(object_path), object_sha256=_sha256(object_path), sim=bool(sim))
    if not sim and params["calibration"] is None:
        params["calibration"] = str(config.calibration_file)
    if not sim and not Path(params["calibration"]).is_file():
        raise InputError("calibration file not found", path=params["calibration"],
                         hint=f"run `rig calibrate ... --out FILE` and name it in [calibration] file of "
                              f"{config.path}, or use --sim")
    return params


def _preset(presets: dict, declared, name):
    if name is not None and name not in presets:
        raise ParamError(f"job parameter {declared.name} = {name!r} is not allowed: it must be one of "
                         + ", ".join(sorted(presets)), hint="the presets of the station configuration")
    return name


def plan_stages(params: dict) -> list[str]:
    """The stages a job with ``params`` runs, in order."""
    return [s.name for s in STAGES if s.planned(params)]


def stage_params(params: dict, stage: str) -> dict:
    """The parameters ``stage`` depends on, as recorded with its run and compared on the next."""
    declared = _stage(stage)
    values = {key: params.get(key, DEFAULTS.get(key)) for key in declared.defaults}
    return declared.recorded(values) if declared.recorded is not None else values


@dataclasses.dataclass
class StageResult:
    stage: str
    status: str  # "ran", "skipped" (complete already)
    seconds: float | None
    summary: dict
    why: str = ""


class Station:
    """Runs jobs of one jobs root.

    Parameters
    ----------
    config : StationConfig
    store : JobStore
    reporter : ProgressReporter, optional
        Progress bars and operator messages (quiet by default).
    stages : sequence of Stage, optional
        The stages, in order (default :data:`rig.stages.STAGES`; tests hand in stand-ins).

    Attributes
    ----------
    listeners : list of callable(event)
        Subscribers to the typed events inside the stages (a console appends itself): the cut's
        holds, resumes, lost connection, alarm and lines (:mod:`fabricate.cut_events`).
    """

    def __init__(self, config: StationConfig, store: JobStore, reporter: ProgressReporter | None = None,
                 *, stages=None):
        self.config = config
        self.stages: dict[str, Stage] = {s.name: s for s in (STAGES if stages is None else stages)}
        self.listeners: list = []
        self.store = store
        self.reporter = reporter or ProgressReporter(False, quiet=True)
        self.interrupted: State | None = None  # the state a dead process left the job in

    # --- entry points ---------------------------------------------------------------------------
    def new_job(self, params: dict, job_id: str | None = None) -> Job:
        return self.store.create(job_id, params=params)

    def run(self, job: Job, *, from_stage: str | None = None, changes: dict | None = None,
            resume: bool = False, stop_after: str | None = None) -> list[StageResult]:
        """Run ``job`` to its end (done, or ready_to_cut when no cut is asked).

        Parameters
        ----------
        job : Job
        from_stage : str, optional
            Re-run from this stage even when it is complete (and every later stage).
        changes : dict, optional
            Changed job parameters; stages that depend on them run again.
        resume : bool
            The operator asked to resume: a job in fault is reset, a job left in a working state
            by a process that died is marked as such (fault, then reset) before going on.
        stop_after : str, optional
            Run no further than this stage (a stage run on its own, e.g. ``rig mesh JOB``): the
            job is left idle with the later stages' records cleared, and ``rig resume`` goes on.
        """
        for name in (from_stage, stop_after):
            if name is not None and name not in self.stages:
                raise InputError(f"unknown stage {name!r}", hint="stages: " + ", ".join(self.stages))
        self._recover(job, resume=resume)
        job.claim()
        previous = _sigterm_raises()
        try:
            if changes:
                params = dict(job.params)
                for key, value in check_params(changes).items():
                    params[key] = {**params.get(key, {}), **value} if isinstance(value, dict) else value
                job.set_params(params)
            if from_stage is not None:
                names = list(self.stages)
                job.invalidate(names[names.index(from_stage):])
            return self._run(job, stop_after=stop_after)
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
            job.release()

    def _recover(self, job: Job, *, resume: bool) -> None:
        state = job.state
        owner = job.owner()
        if owner is not None and owner != os.getpid():
            raise JobStateError(f"job {job.id} is being worked on by process {owner}",
                                hint=f"wait for it, or `rig abort {job.id}`")
        if state in WORKING_STATES:
            if not resume:
                raise JobStateError(f"job {job.id} was left {state.value} by a process that ended",
                                    hint=f"`rig resume {job.id}` finishes it")
            job.move(State.FAULT, f"the process working on the job ended during {state.value}")
            self.interrupted = state
            state = State.FAULT
        if state is State.FAULT:
            if not resume:
                raise JobStateError(f"job {job.id} is in fault: {job.last_fault_reason()}",
                                    hint=f"fix the cause, then `rig resume {job.id}` resets and finishes it")
            job.move(State.IDLE, "reset by rig resume")

    def _run(self, job: Job, stop_after: str | None = None) -> list[StageResult]:
        params = job.params
        full_plan = self._plan(params)
        if stop_after is not None and stop_after not in full_plan:
            raise InputError(f"this job has no {stop_after} stage", hint="its stages: " + ", ".join(full_plan))
        plan = full_plan if stop_after is None else full_plan[:full_plan.index(stop_after) + 1]
        partial = len(plan) < len(full_plan)   # the stages after stop_after wait for rig resume
        results: list[StageResult] = []
        first, first_why = None, ""
        for stage in plan:
            ok, why = job.stage_complete(stage, stage_params(params, stage))
            record = job.stage(stage)
            if self.stages[stage].resumable and record and record["status"] == "running":
                ok, why = False, f"the {stage} was interrupted"
            if not ok:
                first, first_why = stage, why
                break
            results.append(StageResult(stage, "skipped", record["seconds"], record["summary"] or {}, why))
            self.reporter.message(f"{stage}: complete already ({why}): not redone")
        state = job.state
        if first is None:
            # Everything is done already: say so, and make the state agree (a partial run leaves
            # the state as it is: the stages after it may be done too).
            if state in (State.IDLE, State.READY_TO_CUT) and not partial:
                self._finish(job, params)
            return results
        if state is State.READY_TO_CUT and self.stages[first].after_ready:
            pass  # straight on to cutting
        elif state in (State.READY_TO_CUT, State.DONE):
            job.move(State.IDLE, f"re-run from {first}")
        elif state is not State.IDLE:
            raise JobStateError(f"job {job.id} is {state.value}; it cannot start {first}")
        # What follows the first stage to run depends on it: its records no longer count. (An
        # interrupted cut keeps its record: it resumes inside its G-code.)
        later = full_plan[full_plan.index(first) + 1:]
        resumes = self.stages[first].resumable
        job.invalidate(later if resumes else [first] + later)
        for name in plan[plan.index(first):]:
            stage = self.stages[name]
            if stage.after_ready:
                self._to_ready(job)
                reason = stage.start_reason or f"{name}: run"
                job.move(stage.state, reason if first_why == "not run yet" or first != name
                         else f"{reason}: {first_why}")
            elif job.state is State.IDLE:
                how = "run" if first_why == "not run yet" else f"run again: {first_why}"
                job.move(stage.state, f"{name}: {how}")
            else:
                job.move(stage.state, f"{_previous(plan, name)} done")
            results.append(self._run_stage(job, name, params))
        if partial:
            job.move(State.IDLE, f"stopped after {stop_after}, run on its own: `rig resume {job.id}` "
                                 "goes on")
            return results
        if job.state == self._made.state:
            job.move(State.READY_TO_CUT, self._made.done)
        self._finish(job, params)
        return results

    @property
    def _made(self) -> Stage:
        """The last stage before ``ready_to_cut`` (the one that makes the sheets)."""
        return [s for s in self.stages.values() if not s.after_ready][-1]

    def _to_ready(self, job: Job) -> None:
        if job.state == self._made.state:
            job.move(State.READY_TO_CUT, self._made.done)
        elif job.state is State.IDLE:
            job.move(State.READY_TO_CUT, "sheets on disk, their checksums match")

    def _finish(self, job: Job, params: dict) -> None:
        state = job.state
        cutting = [s for s in self.stages.values() if s.after_ready and s.state == state]
        if cutting:
            job.move(State.DONE, cutting[0].done)
        elif state is State.READY_TO_CUT and params.get("paper"):
            job.move(State.DONE, "no cutting asked: sheets are for paper")
        elif state is State.IDLE:
            job.move(State.READY_TO_CUT, "sheets on disk, their checksums match")
            if any(self.stages[name].after_ready for name in self._plan(params)):
                job.move(State.DONE, "every stage complete already, the cut included")

    def _plan(self, params: dict) -> list[str]:
        return [name for name, s in self.stages.items() if s.planned(params)]

    # --- one stage ------------------------------------------------------------------------------
    def _run_stage(self, job: Job, name: str, params: dict) -> StageResult:
        stage = self.stages[name]
        sparams = stage_params(params, name)
        record = job.stage(name)
        if not stage.resumable or not record or record["status"] != "running":
            job.stage_started(name, sparams)
        self.reporter.message(f"{name}: running")
        start = time.perf_counter()
        try:
            with self.reporter.stage(name) as progress:
                context = StageContext(job=job, params=params, devices=self.devices(params),
                                       config=self.config, progress=progress, say=self.reporter.message,
                                       rng=self._rng(params, name), staging=lambda: self._staging(job, name),
                                       interrupted=self.interrupted, listeners=self.listeners)
                summary, artifacts = stage.run(context)
                summary = _unstaged(_jsonable(summary), job.dir)
        except KeyboardInterrupt as exc:
            how = str(exc) or "operator interrupted"
            job.stage_failed(name, f"{how} {name}")
            if job.state in WORKING_STATES:
                job.move(State.IDLE, f"abort: {how} {name}")
            raise
        except LeafweaveError as exc:
            _name_job_files(exc, job.dir)
            job.stage_failed(name, str(exc))
            where = f"{exc.path}: " if exc.path else ""
            job.move(State.FAULT, f"{name} failed: {where}{exc.message}")
            raise
        except Exception as exc:
            if _ABORTED.is_set():
                # the abort's exception surfaced as another one (it hit an import or C code)
                from .cutting_job import OperatorAbort

                job.stage_failed(name, f"rig abort during {name}")
                if job.state in WORKING_STATES:
                    job.move(State.IDLE, f"abort: rig abort during {name}")
                raise OperatorAbort("rig abort during") from exc
            what = job_paths(repr(exc), job.dir)
            job.stage_failed(name, f"internal error: {what}")
            job.move(State.FAULT, f"{name} failed with an internal error: {what}")
            raise
        seconds = time.perf_counter() - start
        job.stage_finished(name, artifacts=artifacts, summary=summary, seconds=seconds)
        self.reporter.message(f"{name}: done in {seconds:.1f} s")
        return StageResult(name, "ran", seconds, summary)

    def devices(self, params: dict) -> DeviceSet:
        """The devices of a job with ``params``: simulated with ``sim``, else the configuration's."""
        return DeviceSet(self.config, simulated=params.get("sim", True),
                         sim_time_scale=float(params.get("sim_time_scale", DEFAULTS["sim_time_scale"])))

    @contextlib.contextmanager
    def _staging(self, job: Job, stage: str):
        """A fresh staging folder with the stage's inputs linked in; outputs promoted on success."""
        tmp = staging_dir(job.dir, stage)
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        inputs = self.stages[stage].inputs
        for name in inputs:
            if (job.dir / name).exists():
                (tmp / name).symlink_to(job.dir / name)
        promoted: list[str] = []
        yield tmp, promoted
        for entry in sorted(tmp.iterdir()):
            if entry.name in inputs or entry.name.startswith("."):
                continue
            _replace(entry, job.dir / entry.name)
            promoted.append(entry.name)
        shutil.rmtree(tmp, ignore_errors=True)

    def _rng(self, params: dict, stage: str) -> np.random.Generator:
        return np.random.default_rng([int(params.get("seed", 0)), STAGE_NAMES.index(stage)])


_ABORTED = threading.Event()  # set by the SIGTERM handler of `rig abort`


def _sigterm_raises():
    """``rig abort`` sends SIGTERM: make it an :class:`OperatorAbort` in the main thread (the cut
    stage replaces this with a safe stop of the laser while it streams). Returns the old handler."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        from .cutting_job import OperatorAbort

        _ABORTED.set()
        raise OperatorAbort("rig abort during")

    return signal.signal(signal.SIGTERM, handler)


def _name_job_files(exc: LeafweaveError, job_dir: Path) -> None:
    """Make ``exc`` name the job's files, not the stage's staging folder (where it read its
    inputs through links and wrote its outputs): its path, message and hint, in place, so that
    what the console prints, the job record and the fault all say ``JOB/foliate/strips.json``."""
    exc.message = job_paths(exc.message, job_dir)
    exc.path = None if exc.path is None else job_paths(exc.path, job_dir)
    exc.hint = None if exc.hint is None else job_paths(exc.hint, job_dir)
    exc.args = (exc.message, *exc.args[1:])


def _unstaged(value, job_dir: Path):
    """A stage's summary with the paths into its staging folder made the job's own."""
    if isinstance(value, str):
        return job_paths(value, job_dir)
    if isinstance(value, dict):
        return {key: _unstaged(v, job_dir) for key, v in value.items()}
    if isinstance(value, list):
        return [_unstaged(v, job_dir) for v in value]
    return value


def _previous(plan: list[str], stage: str) -> str:
    i = plan.index(stage)
    return plan[i - 1] if i else "start"


def _replace(src: Path, dest: Path) -> None:
    """Put ``src`` at ``dest`` by rename; an old ``dest`` is moved aside first and then removed."""
    if dest.is_symlink() or dest.exists():
        old = dest.with_name(f".old-{dest.name}")
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old)
        elif old.exists() or old.is_symlink():
            old.unlink()
        os.replace(dest, old)
        os.replace(src, dest)
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink(missing_ok=True)
    else:
        os.replace(src, dest)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _jsonable(summary) -> dict:
    import json

    from geometry.files import _json_default

    if summary is None:
        return {}
    # keys starting with "_" hold in-memory objects for the caller, not results to keep
    summary = {k: v for k, v in summary.items() if not str(k).startswith("_")}
    return json.loads(json.dumps(summary, default=_json_default))
