"""The station side of the web console: starting jobs, the buttons, the interlocks, the frame.

Work runs on the server, never in the browser: each job runs in a worker process
(:mod:`rig.web.worker`) that the console starts and reaps, and that the job store records as the
job's owner, so ``rig abort``/``rig status`` in a terminal and every browser see one job. Pause,
resume and abort go through :mod:`rig.aborting`, the code of ``rig abort``. The frame runs in a
thread of the server, on the cut devices (controller and station I/O) of the station.

The cut devices: with ``--sim`` and no configured controller, the server starts the emulators
(the ``"cut"`` backend of :mod:`rig.device_registry`) once, for its whole life, so that the
interlocks can be shown before any job cuts and every job and frame uses the same machine; the
jobs are given their URLs as the ``port`` and ``io`` job parameters, as ``rig run --port`` would.
"""
from __future__ import annotations

import contextlib
import logging
import subprocess
import sys
import threading
import time
from pathlib import Path

from geometry.errors import InputError, JobStateError, SafetyStop

from ..aborting import abort_job, signal_cut
from ..config import StationConfig
from ..jobstore import Job, JobStore
from ..state_machine import State

log = logging.getLogger(__name__)

CUTTING_STATES = (State.CUTTING, State.PAUSED)
INTERLOCK_POLL_S = 0.3


class Console:
    """What the web console does to the station.

    Parameters
    ----------
    config : StationConfig
    store : JobStore
    sim : bool
        Jobs run on the simulators (``rig serve --sim``).
    port, io : str, optional
        The controller's pyserial URL and the station I/O's ``HOST:PORT`` every job and frame
        uses (None: the configuration's; with ``sim``, emulators started by :meth:`open`).
    sim_time_scale : float
        With ``sim``: how much faster than real time the emulated laser runs.
    """

    def __init__(self, config: StationConfig, store: JobStore, *, sim: bool = False, port: str | None = None,
                 io: str | None = None, sim_time_scale: float = 50.0):
        self.config, self.store, self.sim = config, store, bool(sim)
        self.port, self.io, self.sim_time_scale = port, io, float(sim_time_scale)
        self._stack = contextlib.ExitStack()
        self._workers: dict[str, subprocess.Popen] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._framing: str | None = None  # the job whose sheet is being framed
        self.interlocks: dict = {"known": False, "reason": "not read yet"}

    # --- life -----------------------------------------------------------------------------------
    def open(self) -> "Console":
        if self.sim and (self.port is None or self.io is None):
            from ..device_set import DeviceSet

            devices = DeviceSet(self.config, simulated=True, sim_time_scale=self.sim_time_scale)
            cut = self._stack.enter_context(devices.cut_devices(port=self.port, io=self.io))
            self.port, self.io = cut.port, cut.io
        elif self.port is None:
            self.port, self.io = self.config.devices.grbl_port, self.io or self.config.devices.modbus_host
        threading.Thread(target=self._watch_interlocks, name="web-interlocks", daemon=True).start()
        return self

    def close(self) -> None:
        """Stop watching; stop every job this server runs safely (a cut: feed hold, laser off)."""
        self._stop.set()
        for job_id, proc in list(self._workers.items()):
            if proc.poll() is None:
                with contextlib.suppress(JobStateError, InputError):
                    abort_job(self.store.job(job_id), timeout=30.0)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=10.0)
        self._stack.close()

    # --- jobs -----------------------------------------------------------------------------------
    def start(self, obj: str, params: dict | None = None) -> Job:
        """Create a job for ``obj`` (a mesh path, or ``sample:NAME`` with the simulator) and run it."""
        from ..stages import ParamError, param
        from ..station import check_params, job_params

        params = dict(params or {})
        if not isinstance(obj, str) or not obj:
            raise InputError('"object" must be a mesh path or "sample:NAME"')
        name = params.pop("name", None)
        for key in params:  # the declarations say which the web may set (not the station's machine)
            if not param(key).web:
                raise ParamError(f"job parameter {key!r} is the station's: it cannot be set from the web")
        check_params(params)  # every value, before anything is written (the sample's mesh, the job)
        if obj.startswith("sample:"):
            if not self.sim:
                raise InputError("samples are for the simulator", hint="serve with --sim, or give a mesh path")
            from ..commands.demo import sample_mesh

            obj_path = sample_mesh(obj.split(":", 1)[1], self.store.root / "samples")
        else:
            obj_path = Path(obj)
        values = job_params(self.config, object_path=obj_path, sim=self.sim, port=self.port, io=self.io,
                            **params)
        if values["cut"] and not values.get("paper"):
            self._require_safe("start a job that cuts")
        job = self.store.create(name, params=values)
        self._spawn(job)
        return job

    def _spawn(self, job: Job, *, resume: bool = False) -> None:
        cmd = [sys.executable, "-m", "rig.web.worker", "--jobs", str(self.store.root), job.id]
        if self.config.path is not None:
            cmd[3:3] = ["--config", str(self.config.path)]
        if self.sim:
            cmd.insert(-1, "--sim")
        if resume:
            cmd.insert(-1, "--resume")
        logfile = open(job.dir / "web-worker.log", "ab")
        # A session of its own: a Ctrl-C in the server's terminal is not a pause of every cut.
        proc = subprocess.Popen(cmd, stdout=logfile, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
        logfile.close()
        with self._lock:
            self._workers[job.id] = proc
        # Until the worker claims the job, it shows no owner: wait a little so the next click sees it.
        deadline = time.monotonic() + 10.0
        while job.owner() is None and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)

    def running(self) -> list[str]:
        """Ids of the jobs this server's workers are running now."""
        with self._lock:
            return [j for j, p in self._workers.items() if p.poll() is None]

    def pause(self, job: Job) -> None:
        signal_cut(job, "pause")
        _wait_state(job, State.PAUSED)

    def resume(self, job: Job) -> None:
        """Resume a paused cut (interlocks closed), or finish a stopped job in a new worker."""
        if job.state is State.PAUSED:
            self._require_safe("resume the cut")
            signal_cut(job, "resume")
            _wait_state(job, State.CUTTING)
            return
        if job.owner() is not None:
            raise JobStateError(f"job {job.id} is {job.state.value} and being worked on")
        if job.state is State.DONE:
            raise JobStateError(f"job {job.id} is done: nothing to resume")
        self._require_safe("resume a job that cuts")
        self._spawn(job, resume=True)

    def abort(self, job: Job) -> dict:
        return abort_job(job, timeout=30.0)

    # --- the frame ------------------------------------------------------------------------------
    def frame(self, job: Job, sheet: int = 1) -> dict:
        """Trace the outline of ``job``'s sheet ``sheet`` with the laser off; returns its summary."""
        from fabricate.framing import frame_sheet

        gcode = job.dir / "sheets" / f"sheet_{sheet:02d}.gcode"
        if not gcode.is_file():
            raise JobStateError(f"job {job.id} has no sheet {sheet} yet", hint="frame once the layout is done")
        busy = [j.id for j in self.store.jobs() if j.state in CUTTING_STATES]
        if busy:
            raise JobStateError(f"job {busy[0]} is cutting: the machine is busy")
        self._require_safe("frame")
        with self._lock:
            if self._framing is not None:
                raise JobStateError(f"a frame of job {self._framing} is being traced")
            self._framing = job.id
        try:
            (job.dir / ".frame").mkdir(exist_ok=True)
            return frame_sheet(gcode, job.dir / ".frame" / f"frame_{gcode.name}", port=self.port, io=self.io)
        finally:
            with self._lock:
                self._framing = None

    @property
    def framing(self) -> str | None:
        return self._framing

    # --- the interlocks -------------------------------------------------------------------------
    def _require_safe(self, what: str) -> None:
        state = self.interlocks
        if self.io is None:
            return  # no station I/O configured: the cut itself warns that nothing is watched
        if not state.get("known"):
            raise SafetyStop(f"cannot {what}: the interlocks are not known ({state.get('reason')})")
        if not state["safe"]:
            raise SafetyStop(f"cannot {what}: {state['reason']}", hint="close the lid and release the emergency stop")

    def _watch_interlocks(self) -> None:
        from fabricate.drivers.station_io import StationIO

        station = None
        delay = 0.0  # the first reading at once: start and frame are refused until it is known
        while not self._stop.wait(delay):
            if self.io is None:
                self.interlocks = {"known": False, "reason": "no station I/O configured"}
                return
            try:
                if station is None:
                    station = StationIO.open(str(self.io), device_id=self.config.devices.modbus_device_id)
                inputs, outputs = station.read_inputs(), station.outputs()
                self.interlocks = {"known": True, "safe": inputs.safe, "reason": inputs.reason,
                                   "lid_closed": inputs.lid_closed, "estop_released": inputs.estop_released,
                                   **outputs, "at": time.time()}
            except Exception as exc:  # a device error: shown, and retried with a new link
                self.interlocks = {"known": False, "reason": f"station I/O not answering: {exc}"}
                if station is not None:
                    with contextlib.suppress(Exception):
                        station.close()
                station = None
            delay = INTERLOCK_POLL_S if station is not None else 1.0  # a failing link: retried gently


def _wait_state(job: Job, state: State, timeout: float = 3.0) -> None:
    """Wait (briefly) until the cut has acted on a signal, so the answer tells the new state."""
    deadline = time.monotonic() + timeout
    while job.state is not state and time.monotonic() < deadline:
        time.sleep(0.05)
