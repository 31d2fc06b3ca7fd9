"""``rig status [JOB] [--json]``: the state of a job (the newest one when JOB is left out).

The JSON schema (``leafweave.job-status/1``) is documented in docs/STATION.md.
"""
from __future__ import annotations

from geometry.errors import InputError

from ._common import add_station_options, open_job_arg, open_store, print_json


def register(subparsers) -> None:
    p = subparsers.add_parser("status", help="state, stages and cut progress of a job",
                              description="Show a job's state. --json prints the documented schema "
                                          "leafweave.job-status/1 (docs/STATION.md).")
    p.add_argument("job", nargs="?", metavar="JOB", help="job id or job folder (default: the newest job)")
    add_station_options(p, sim=False)
    p.set_defaults(func=run)


def run(args) -> int:
    if args.job:
        _, store, job = open_job_arg(args, args.job)
    else:
        _, store = open_store(args, create=False)
        job = store.latest()
        if job is None:
            raise InputError("there are no jobs yet", path=store.root, hint="start one with `rig run` or `rig demo`")
    from rig.station import plan_stages

    status = job.status(plan=plan_stages(job.params))
    if args.json:
        print_json(status)
    else:
        print_status(status)
    return 0


def print_status(status: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    line = f"job {status['job']}: [bold]{status['state']}[/bold]"
    if status["fault"]:
        line += f"  (fault: {status['fault']})"
    if status["owner_pid"]:
        line += f"  worked on by process {status['owner_pid']}"
    console.print(line)
    console.print(f"folder: {status['dir']}")
    table = Table()
    for col in ("stage", "status", "seconds", "artifacts", "error"):
        table.add_column(col)
    for s in status["stages"]:
        table.add_row(s["stage"], s["status"], "-" if s["seconds"] is None else f"{s['seconds']:.1f}",
                      str(s["artifacts"]), s["error"] or "")
    console.print(table)
    for f in status["cut"]:
        console.print(f"{f['file']}: {f['last_acked']}/{f['lines']} lines acknowledged, "
                      f"{f['last_sent']} sent{' (done)' if f['done'] else ''}")
    if status["history"]:
        last = status["history"][-1]
        console.print(f"last transition: {last['from']} -> {last['to']} ({last['reason']})")
