"""A strict checker for laser G-code, used by the tests and by ``rig cut`` before streaming.

Rules (each violation is reported with its line number):

- **Words**: only ``G0 G1 G17 G21 G90 G94 M4 M5`` and ``X Y F S``, one motion command per line;
  comments in ``;`` or ``( )``. No inch mode, no relative mode, no ``M3`` (constant power would burn
  corners), no Z.
- **Lines** at most 80 characters as written, and at most 79 as sent (what GRBL keeps of a line,
  :func:`~fabricate.gcode_reader.sendable`, must fit its 80-byte line buffer with the terminator:
  protocol.c answers ``error:11`` otherwise). No ``/``: GRBL does not support block delete and runs
  such a line (protocol.c ignores the character).
- **Set-up**: ``G21`` and ``G90`` before the first motion, a feed before the first ``G1``.
- **Power**: ``S`` from 0 to ``max_power``.
- **Bounds**: every target inside the bed, ``[0, width] x [0, height]``.
- **Laser off on rapids**: no ``G0`` while ``M4`` is in effect, and ``M5`` at the end.
- **Cut order**: nothing is lasered inside a closed contour after that contour has been cut (a
  freed part may shift: marks, labels and inner contours go first). If the program marks its
  operations with ``; op: NAME`` comments, no ``engrave`` or ``score`` section may follow ``cut``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon

from geometry.errors import InputError

from .gcode_reader import GcodeReader, operation, sendable, strip_comment

MAX_LINE = 80
ALLOWED_G = {0, 1, 17, 21, 90, 94}
ALLOWED_M = {4, 5}


@dataclass
class CheckResult:
    """What :func:`check_gcode` found."""

    problems: list = field(default_factory=list)     # (line number, message)
    lines: int = 0
    moves: int = 0
    bounds: tuple = (0.0, 0.0, 0.0, 0.0)              # xmin, ymin, xmax, ymax of all targets
    closed_contours: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems

    def messages(self, limit: int = 20) -> list:
        return [f"line {n}: {m}" if n else m for n, m in self.problems[:limit]]


def check_gcode(text: str, *, bed=(600.0, 400.0), max_power: int = 1000) -> CheckResult:
    """Check a laser program against the rules above; see :class:`CheckResult`.

    The words and the modal state (motion, feed, power, position) come from
    :class:`fabricate.gcode_reader.GcodeReader`; this function only judges them.
    """
    res = CheckResult()
    W, H = float(bed[0]), float(bed[1])
    units = absolute = False  # G21 and G90 stated (GRBL's defaults are not relied on)
    laser = False
    last_m = None
    seen_cut_section = False
    sections = False
    section = ""
    runs = []            # laser-on polylines: (first line number, points, section, power)
    current = None
    xs, ys = [], []
    reader = GcodeReader()
    state = reader.state
    for block in reader.blocks(text):
        n, raw, words = block.number, block.text, block.words
        res.lines = n
        if len(raw) > MAX_LINE:
            res.problems.append((n, f"{len(raw)} characters, more than {MAX_LINE}"))
        elif len(sendable(raw)) >= MAX_LINE:
            res.problems.append((n, f"{len(sendable(raw))} characters sent, more than GRBL's {MAX_LINE - 1}"))
        if "/" in strip_comment(raw):
            res.problems.append((n, "'/' (block delete): GRBL ignores it and runs the line"))
        name = operation(raw)
        if name:
            sections, section = True, name
            if name == "cut":
                seen_cut_section = True
            elif seen_cut_section and name in ("engrave", "score"):
                res.problems.append((n, f"{name} section after the cut section"))
        if block.error:
            res.problems.append((n, block.error))
            continue
        if not words:
            continue
        has_xy = False
        motion_words = 0
        for letter, value in words:
            if letter == "G":
                if value != int(value) or int(value) not in ALLOWED_G:
                    res.problems.append((n, f"unsupported G{value:g}"))
                    continue
                g = int(value)
                if g in (0, 1):
                    motion_words += 1
                elif g == 21:
                    units = True
                elif g == 90:
                    absolute = True
            elif letter == "M":
                if value != int(value) or int(value) not in ALLOWED_M:
                    res.problems.append((n, f"unsupported M{value:g}"))
                    continue
                last_m = int(value)
                if last_m == 4:
                    laser = True
                    current = None
                else:
                    laser = False
                    if current is not None and len(current[1]) >= 2:
                        runs.append(current)
                    current = None
            elif letter == "S":
                if not 0 <= value <= max_power:
                    res.problems.append((n, f"S{value:g} outside 0..{max_power}"))
            elif letter == "F":
                if value <= 0:
                    res.problems.append((n, f"F{value:g} must be positive"))
            elif letter in "XY":
                has_xy = True
            else:
                res.problems.append((n, f"unsupported word {letter}{value:g}"))
        if motion_words > 1:
            res.problems.append((n, "more than one motion command on a line"))
        if not has_xy:
            continue
        mode = state.motion
        if mode is None:
            res.problems.append((n, "coordinates without G0 or G1"))
            continue
        if not units:
            res.problems.append((n, "motion before G21 (millimetres)"))
            units = True
        if not absolute:
            res.problems.append((n, "motion before G90 (absolute coordinates)"))
            absolute = True
        pos, target = np.array(block.start[:2]), np.array(state.position[:2])
        if not (0.0 <= target[0] <= W and 0.0 <= target[1] <= H):
            res.problems.append((n, f"X{target[0]:g} Y{target[1]:g} outside the {W:g} x {H:g} mm bed"))
        if mode == 0 and laser:
            res.problems.append((n, "rapid (G0) with the laser on: M5 first"))
        if mode == 1 and state.feed is None:
            res.problems.append((n, "G1 before any feed rate F"))
        if laser and mode == 1:
            if current is None:
                current = (n, [pos], section, state.power or 0.0)
            current[1].append(target)
        res.moves += 1
        xs.append(target[0])
        ys.append(target[1])
    if current is not None and len(current[1]) >= 2:
        runs.append(current)
    if laser or last_m != 5:
        res.problems.append((0, "the program does not end with the laser off (M5)"))
    if xs:
        res.bounds = (min(xs), min(ys), max(xs), max(ys))
    res.problems.extend(_cut_order_problems(runs, res, sections))
    return res


def _cut_order_problems(runs, res: CheckResult, sections: bool) -> list:
    """Laser-on runs that lie inside a contour closed (cut) before them.

    Which closed runs are cuts: those of the ``cut`` section when the program names its sections,
    else those at the highest power of the program (a closed engraved ``O`` frees nothing).
    """
    problems = []
    closed = []
    top = max((r[3] for r in runs), default=0.0)
    for k, (n, pts, section, power) in enumerate(runs):
        if (section != "cut") if sections else (power < top):
            continue
        P = np.asarray(pts)
        if len(P) >= 4 and np.hypot(*(P[0] - P[-1])) < 1e-3:
            poly = Polygon(P[:-1])
            if poly.is_valid and poly.area > 1e-6:
                closed.append((k, n, poly))
    res.closed_contours = len(closed)
    if not closed:
        return problems
    allP = np.concatenate([np.asarray(r[1]) for r in runs])
    rid = np.concatenate([np.full(len(r[1]), k) for k, r in enumerate(runs)])
    for k, n, poly in closed:
        x0, y0, x1, y1 = poly.bounds
        sel = np.flatnonzero((rid > k) & (allP[:, 0] > x0) & (allP[:, 0] < x1)
                             & (allP[:, 1] > y0) & (allP[:, 1] < y1))
        if not len(sel):
            continue
        inside = shapely.contains_xy(poly, allP[sel, 0], allP[sel, 1])
        for r in np.unique(rid[sel[inside]]):
            problems.append((runs[r][0], f"lasers inside the contour cut at line {n} after it was cut"))
    return problems


def check_gcode_file(path, *, bed=(600.0, 400.0), max_power: int = 1000) -> CheckResult:
    """Check a file; raise :class:`InputError` listing the first problems if it breaks a rule."""
    try:
        text = open(path, encoding="ascii").read()
    except FileNotFoundError:
        raise InputError("G-code file not found", path=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the G-code file: {exc}", path=path) from None
    res = check_gcode(text, bed=bed, max_power=max_power)
    if not res.ok:
        more = f" (and {len(res.problems) - 5} more)" if len(res.problems) > 5 else ""
        raise InputError("G-code fails the checks: " + "; ".join(res.messages(5)) + more, path=path,
                         hint="regenerate it with `rig layout`, or fix the lines named")
    return res
