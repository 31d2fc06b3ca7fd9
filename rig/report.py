"""The end-of-job summary: what was made, where, and how long each stage took.

:func:`job_summary` builds it as a dict (the ``--json`` output of ``rig run``, ``rig demo`` and
``rig resume``); :func:`print_summary` draws it as rich tables for a person.
"""
from __future__ import annotations

import sys

from .jobstore import STAGES, Job

#: What each stage makes, for the "what was made" column: (path in the job folder, description).
STAGE_OUTPUTS = {
    "calibrate": [("calibration.json", "camera, projector and turntable calibration")],
    "scan": [("views", "decoded views and point clouds"), ("scan.json", "per-view figures")],
    "mesh": [("mesh.ply", "merged, remeshed surface"), ("mesh.json", "topology, quality, registration")],
    "foliate": [("foliate/strips.json", "the strips, 3D and flattened"),
                ("foliate/conformal.obj", "conformal map (mesh with uv)"),
                ("foliate/report.json", "topology, modulus, strip figures"),
                ("foliate/strips.svg", "every flattened strip, true size"),
                ("foliate/assembly.md", "weaving guide")],
    "layout": [("sheets", "sheets: SVG, DXF, PDF, G-code")],
    "cut": [("cut.json", "stream record")],
}


def job_summary(job: Job, results=None, pictures=None) -> dict:
    """The summary of ``job`` (schema ``leafweave.job-summary/1``, docs/STATION.md)."""
    ran = {r.stage: r.status for r in (results or [])}
    stages = []
    for stage in STAGES:
        record = job.stage(stage)
        if record is None:
            continue
        made = [{"path": str(job.dir / rel), "what": what}
                for rel, what in STAGE_OUTPUTS[stage] if (job.dir / rel).exists()]
        stages.append({
            "stage": stage,
            "status": record["status"],
            "this_run": ran.get(stage, "not run"),
            "seconds": record["seconds"],
            "made": made,
            "timings_s": (record["summary"] or {}).get("timings_s"),
        })
    total = sum(s["seconds"] or 0.0 for s in stages if s["this_run"] == "ran")
    return {
        "schema": "leafweave.job-summary/1",
        "job": job.id,
        "dir": str(job.dir),
        "state": job.state.value,
        "stages": stages,
        "seconds_this_run": total,
        "cut": job.gcode_progress(),
        "cut_resumed": ((job.stage("cut") or {}).get("summary") or {}).get("resumed", []),
        "pictures": [dict(p) for p in (pictures or [])],
    }


def print_summary(summary: dict, file=None) -> None:
    """Print ``summary`` as tables (stages, pictures) for a person."""
    from rich.console import Console
    from rich.table import Table

    console = Console(file=file or sys.stdout, soft_wrap=False, width=max(100, Console().width))
    table = Table(title=f"job {summary['job']}: {summary['state']}", title_justify="left")
    table.add_column("stage")
    table.add_column("this run")
    table.add_column("seconds", justify="right")
    table.add_column("made")
    for s in summary["stages"]:
        made = "\n".join(f"{_short(m['path'], summary['dir'])}  ({m['what']})" for m in s["made"]) or "-"
        seconds = "-" if s["seconds"] is None else f"{s['seconds']:.1f}"
        table.add_row(s["stage"], s["this_run"], seconds, made)
    console.print(table)
    if summary["cut"]:
        cut = Table(title="G-code streamed", title_justify="left")
        for col in ("file", "lines", "sent", "acknowledged", "done"):
            cut.add_column(col)
        for f in summary["cut"]:
            cut.add_row(f["file"], str(f["lines"]), str(f["last_sent"]), str(f["last_acked"]),
                        "yes" if f["done"] else "no")
        console.print(cut)
    for r in summary.get("cut_resumed") or []:
        console.print(f"{r['file']} resumed from line {r['line']}: {r['why']}")
    if summary["pictures"]:
        pics = Table(title="pictures", title_justify="left")
        pics.add_column("what")
        pics.add_column("file")
        pics.add_column("by")
        for p in summary["pictures"]:
            pics.add_row(p["what"], _short(p["path"], summary["dir"]), p["by"])
        console.print(pics)
    console.print(f"job folder: {summary['dir']}")
    console.print(f"time of this run: {summary['seconds_this_run']:.1f} s")


def _short(path: str, base: str) -> str:
    return path[len(base) + 1:] if path.startswith(base + "/") else path
