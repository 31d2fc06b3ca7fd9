"""Stopping a job from outside the process working on it: what ``rig abort`` and the web console do.

The process working on a job (its ``owner_pid`` in the job store) is sent SIGTERM: while cutting
that is a safe stop (feed hold, wait for the hold, soft reset, laser off, :mod:`rig.cutting_job`);
in the other stages the stage stops at once (its half-made outputs stay in its staging folder and
never count). The job then goes to ``idle``. A job left in a working state by a process that has
died goes to ``idle`` directly.

Pausing and resuming a cut from outside are signals too: SIGUSR1 holds (feed hold, laser enable
off), SIGUSR2 resumes (when the interlocks are closed), the same :class:`fabricate.cutting.JobControl`
requests as Ctrl-C and Enter in the console that runs the cut.
"""
from __future__ import annotations

import os
import signal
import time

from geometry.errors import JobStateError

from .cutting_job import PAUSE_SIGNAL, RESUME_SIGNAL
from .state_machine import WORKING_STATES, State

__all__ = ["PAUSE_SIGNAL", "RESUME_SIGNAL", "abort_job", "signal_cut"]


def abort_job(job, *, timeout: float = 30.0) -> dict:
    """Stop ``job``; returns ``{"job", "state", "was", "how"}``. JobStateError when nothing runs."""
    state = job.state
    owner = job.owner()
    if owner is not None:
        os.kill(owner, signal.SIGTERM)
        deadline = time.monotonic() + timeout
        while job.owner() is not None and time.monotonic() < deadline:
            time.sleep(0.05)
        if job.owner() is not None:
            raise JobStateError(f"process {owner} did not stop within {timeout:g} s",
                                hint="check the machine; run `rig abort` again or stop the process")
        how = f"process {owner} stopped"
    elif state in WORKING_STATES:
        job.move(State.IDLE, f"aborted by the operator (the process working on it during {state.value} had ended)")
        how = "no process was working on it"
    elif state is State.FAULT:
        raise JobStateError(f"job {job.id} is in fault ({job.last_fault_reason()}): nothing runs to abort",
                            hint=f"fix the cause, then `rig resume {job.id}` resets and finishes it")
    else:
        raise JobStateError(f"job {job.id} is {state.value}: nothing runs to abort")
    return {"job": job.id, "state": job.state.value, "was": state.value, "how": how}


def signal_cut(job, what: str) -> None:
    """Pause (``"pause"``) or resume (``"resume"``) the cut of ``job`` in the process cutting it."""
    state = job.state.value
    wanted = {"pause": "cutting", "resume": "paused"}[what]
    if state != wanted:
        raise JobStateError(f"job {job.id} is {state}: only a job {wanted} can be {what}d")
    owner = job.owner()
    if owner is None:
        raise JobStateError(f"job {job.id} is {state} but no process is cutting it",
                            hint=f"`rig resume {job.id}` continues it")
    os.kill(owner, PAUSE_SIGNAL if what == "pause" else RESUME_SIGNAL)
