"""``rig abort JOB``: stop a job. Its artifacts stay; ``rig resume JOB`` continues it later.

A process working on the job is sent SIGTERM: while cutting that is a safe stop (feed hold, wait
for the hold, soft reset, laser off); in the other stages the stage stops at once (its half-made
outputs stay in its staging folder and never count). The job then goes to ``idle``. A job left in
a working state by a process that has died goes to ``idle`` directly.
"""
from __future__ import annotations

import os
import signal
import time

from geometry.errors import JobStateError

from ._common import add_station_options, open_job_arg, print_json


def register(subparsers) -> None:
    p = subparsers.add_parser("abort", help="stop a job (a cut: feed hold, laser off); rig resume continues it",
                              description='Stop a job: a cut stops safely (feed hold, laser off, reset); its artifacts stay and `rig resume JOB` continues it.')
    p.add_argument("job", metavar="JOB", help="job id or job folder")
    p.add_argument("--timeout", type=float, default=30.0, metavar="S",
                   help="seconds to wait for the working process to stop (default 30)")
    add_station_options(p, sim=False)
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.state_machine import WORKING_STATES, State

    _, store, job = open_job_arg(args, args.job)
    state = job.state
    owner = job.owner()
    if owner is not None:
        os.kill(owner, signal.SIGTERM)
        deadline = time.monotonic() + args.timeout
        while job.owner() is not None and time.monotonic() < deadline:
            time.sleep(0.05)
        if job.owner() is not None:
            raise JobStateError(f"process {owner} did not stop within {args.timeout:g} s",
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
    result = {"job": job.id, "state": job.state.value, "was": state.value, "how": how}
    if args.json:
        print_json(result)
    else:
        print(f"job {job.id}: {state.value} -> {job.state.value} ({how})")
    return 0
