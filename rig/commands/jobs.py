"""``rig jobs``: every job of the jobs root, newest first."""
from __future__ import annotations

import time
from pathlib import Path

from ._common import add_station_options, open_store, print_json


def register(subparsers) -> None:
    p = subparsers.add_parser("jobs", help="list the jobs of the jobs root")
    add_station_options(p, sim=False)
    p.set_defaults(func=run)


def run(args) -> int:
    _, store = open_store(args, create=False)
    rows = []
    for job in store.jobs():
        status = job.status()
        rows.append({"job": job.id, "state": status["state"], "created": status["created"],
                     "updated": status["updated"], "object": status["params"].get("object"),
                     "dir": status["dir"]})
    if args.json:
        print_json({"schema": "leafweave.jobs/1", "root": str(store.root), "jobs": rows})
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"jobs in {store.root}", title_justify="left")
    for col in ("job", "state", "created", "object"):
        table.add_column(col)
    for r in rows:
        table.add_row(r["job"], r["state"], time.strftime("%Y-%m-%d %H:%M", time.localtime(r["created"])),
                      Path(r["object"]).name if r["object"] else "-")
    Console().print(table if rows else f"no jobs in {store.root}")
    return 0
