"""The end-of-job summary: what was made, where, and how long each stage took.

:func:`job_summary` builds it as a dict (the ``--json`` output of ``rig run``, ``rig demo`` and
``rig resume``); :func:`print_summary` draws it as rich tables for a person.
"""
from __future__ import annotations

import os
import sys

from .jobstore import Job
from .stages import STAGES

def job_summary(job: Job, results=None, pictures=None) -> dict:
    """The summary of ``job`` (schema ``leafweave.job-summary/1``, docs/STATION.md)."""
    ran = {r.stage: r.status for r in (results or [])}
    stages = []
    for declared in STAGES:
        stage = declared.name
        record = job.stage(stage)
        if record is None:
            continue
        made = [{"path": str(job.dir / rel), "what": _describe(job.dir, rel, what)}
                for rel, what in declared.outputs if (job.dir / rel).exists()]
        stages.append({
            "stage": stage,
            "status": record["status"],
            "this_run": ran.get(stage, "not run"),
            "seconds": record["seconds"],
            "made": made,
            "figures": figures(stage, record["summary"] or {}),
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


def figures(stage: str, summary: dict) -> str:
    """One line of the figures a person checks first, from a stage's summary ('' if none)."""
    g = summary.get
    try:
        if stage == "calibrate" and g("stereo_rms") is not None:
            return f"stereo RMS {g('stereo_rms'):.3f} px, {g('poses')} poses"
        if stage == "scan" and g("points_total"):
            text = f"{g('points_total'):,} points in {len(g('views') or [])} views"
            if g("truth_rms_mm") is not None:
                text += f", {g('truth_rms_mm'):.3f} mm RMS from the truth"
            return text
        if stage == "mesh" and g("topology"):
            t = g("topology")
            return f"{t['vertices']:,} vertices, genus {t['genus']}, {t['boundaries']} boundaries"
        if stage == "foliate" and g("strips"):
            st = g("strips")
            return f"{g('case')}: {st['h']} + {st['v']} strips, {st['length_mm'] / 1000:.1f} m, {st['crossings']} crossings"
        if stage == "layout" and g("sheet_count"):
            return (f"{g('sheet_count')} sheet(s), utilisation {100 * g('utilisation'):.0f}%, "
                    f"cut estimate {g('estimated_s') / 60:.1f} min")
        if stage == "cut" and g("sheets") is not None:
            lines = sum(s.get("lines", 0) for s in g("sheets"))
            resumed = g("resumed") or []
            return f"{lines:,} lines streamed" + (f", resumed at line {resumed[0]['line']}" if resumed else "")
    except (KeyError, TypeError, ValueError):
        return ""  # a stage's summary changed shape: the figures are a courtesy, not a contract
    return ""


def _describe(job_dir, rel: str, what: str) -> str:
    if rel == "views":
        return f"{len(list((job_dir / 'views').glob('*/cloud.ply')))} views: decoded maps, point clouds, poses"
    if rel == "sheets":
        n = len(list((job_dir / "sheets").glob("sheet_*.gcode")))
        return f"{n} sheet{'s' * (n != 1)}: SVG, DXF, PNG, G-code each; sheets.pdf to print"
    return what


def print_summary(summary: dict, file=None) -> None:
    """Print ``summary`` as tables (stages, pictures) for a person."""
    from rich.console import Console
    from rich.table import Table

    console = Console(file=file or sys.stdout, soft_wrap=False, width=max(150, Console().width))
    table = Table(title=f"job {summary['job']}: {summary['state']}", title_justify="left")
    table.add_column("stage")
    table.add_column("this run")
    table.add_column("seconds", justify="right")
    table.add_column("figures")
    table.add_column("made")
    for s in summary["stages"]:
        made = "\n".join(_short(m["path"], summary["dir"]) + ("/" if os.path.isdir(m["path"]) else "")
                         for m in s["made"]) or "-"
        seconds = "-" if s["seconds"] is None else f"{s['seconds']:.1f}"
        table.add_row(s["stage"], s["this_run"], seconds, s.get("figures") or "", made)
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
