"""What a job page shows beyond ``rig status --json``: progress, the laser, pictures, toolpaths.

All of it is read from the job store and the job folder, so it is the same whichever process runs
the job (a worker of this server, or ``rig run`` in a terminal; the latter keeps no progress note,
and the page then shows the cut's line counts only).
"""
from __future__ import annotations

import functools
from pathlib import Path

from ..jobstore import Job
from .worker import POSITION_NOTE, PROGRESS_NOTE

#: The pictures each stage makes (glob patterns in the job folder), in the order of the stages.
STAGE_PICTURES = {
    "scan": ("views/*/quality.png", "pictures/scan_views.png"),
    "mesh": ("pictures/mesh.png",),
    "foliate": ("foliate/*.png", "pictures/strips*.png", "pictures/conformal*.png"),
    "layout": ("sheets/*.png", "pictures/sheet*.png"),
    "cut": ("pictures/weave*.png", "pictures/*.png"),
}


def pictures(job: Job) -> list[dict]:
    """``[{stage, path}]``: the PNGs of the job folder (each once, under the first stage naming it)."""
    seen, out = set(), []
    for stage, patterns in STAGE_PICTURES.items():
        for pattern in patterns:
            for path in sorted(job.dir.glob(pattern)):
                if path.name.startswith("."):
                    continue  # a picture being written (geometry.files.atomic_path's temporary name)
                rel = path.relative_to(job.dir).as_posix()
                if rel not in seen:
                    seen.add(rel)
                    out.append({"stage": stage, "path": rel})
    return out


def live(job: Job) -> dict:
    """The running stage's progress, the laser's last reported position, the pictures."""
    return {"job": job.id, "progress": job.note(PROGRESS_NOTE), "position": job.note(POSITION_NOTE),
            "pictures": pictures(job)}


def sheet_files(job: Job) -> list[str]:
    return [p.relative_to(job.dir).as_posix() for p in sorted((job.dir / "sheets").glob("sheet_*.gcode"))]


def toolpath(path: Path) -> dict:
    """The moves of a sheet's G-code for drawing: ``{"segments": [[line, x0, y0, x1, y1, burn]], "extent"}``."""
    stat = path.stat()
    return _toolpath(str(path), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=16)
def _toolpath(path: str, mtime_ns: int, size: int) -> dict:
    from fabricate.gcode_reader import GcodeReader

    reader = GcodeReader()
    segments = []
    for block in reader.blocks(Path(path).read_text(encoding="ascii")):
        if not (block.has("X") or block.has("Y")):
            continue
        s = reader.state
        burn = s.motion in (1, 2, 3) and s.laser_on and (s.power or 0) > 0
        segments.append([block.number, round(block.start[0], 2), round(block.start[1], 2),
                         round(s.position[0], 2), round(s.position[1], 2), int(burn)])
    xs = [v for seg in segments for v in (seg[1], seg[3])] or [0.0]
    ys = [v for seg in segments for v in (seg[2], seg[4])] or [0.0]
    return {"segments": segments, "extent": [min(xs), min(ys), max(xs), max(ys)]}
