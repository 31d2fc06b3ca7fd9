"""``rig abort JOB``: stop a job. Its artifacts stay; ``rig resume JOB`` continues it later.

A process working on the job is sent SIGTERM: while cutting that is a safe stop (feed hold, wait
for the hold, soft reset, laser off); in the other stages the stage stops at once (its half-made
outputs stay in its staging folder and never count). The job then goes to ``idle``. A job left in
a working state by a process that has died goes to ``idle`` directly.
"""
from __future__ import annotations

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
    from rig.aborting import abort_job

    _, store, job = open_job_arg(args, args.job)
    result = abort_job(job, timeout=args.timeout)
    if args.json:
        print_json(result)
    else:
        print(f"job {job.id}: {result['was']} -> {result['state']} ({result['how']})")
    return 0
