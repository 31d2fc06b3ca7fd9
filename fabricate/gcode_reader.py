"""Reading G-code: lines into words, and the modal state followed through a program, once.

Every part of the station that reads G-code goes through here: the checker
(:mod:`fabricate.gcode_check`), the time estimate (:func:`parse_moves`, for
:func:`fabricate.gcode.estimate_gcode_seconds`), the resume logic
(:func:`fabricate.cutting.resume_preamble`, :func:`rig.cutting_job.line_times`) and the toolpath
pictures (:mod:`rig.pictures`). So they agree on what a line says and on where the machine is
after it.

A line is read as GRBL 1.1 reads it: first what ``protocol_main_loop`` (grbl/protocol.c) keeps of it
(:func:`sendable`: comments in ``( )`` and after ``;`` left out, a ``;`` inside ``( )`` belonging to
that comment and a ``(`` never closed running to the end of the line; every character up to ``' '``
and every ``/`` thrown away, so ``Y - 2`` is ``Y-2`` and ``X1 0`` is ``X10``; ``a``-``z`` upper-cased),
then the words as ``gc_execute_line`` (grbl/gcode.c) and ``read_float`` (grbl/nuts_bolts.c) read
them: a letter ``A``-``Z``, an optional sign, digits with at most one ``.`` and at least one digit,
no exponent. The ``; estimated_s:`` header (:func:`estimated_seconds`) is read here too, for
:func:`fabricate.cutting.read_gcode`. The modal state follows
GRBL's power-on defaults (G21 millimetres, G90 absolute, laser off) and the words::

    G0 G1 G2 G3   motion mode (None until one is given; GRBL would move in G0)
    G20 G21       inches, millimetres (positions are kept in millimetres)
    G90 G91       absolute, relative coordinates
    G4 P          dwell of P seconds (that line only)
    M3 M4 M5      laser on at constant power, laser on at dynamic power, laser off
    M2 M30        program end: laser off, absolute coordinates
    F S           feed (as written: per minute in the current units), laser power
    X Y Z         the target, whatever the motion mode (GRBL moves in the modal one)
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

__all__ = ["ModalState", "Block", "GcodeReader", "parse_line", "strip_comment", "sendable", "operation",
           "estimated_seconds", "waits_for_planner", "has_axes", "parse_moves"]

# read_float (grbl/nuts_bolts.c) on the kept line: sign, digits, one decimal point, a digit at least
_NUMBER = r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)"
_WORD = re.compile(rf"([A-Z])({_NUMBER})")
_LINE = re.compile(rf"(?:[A-Z]{_NUMBER})*")
_OP = re.compile(r";\s*op:\s*(\w+)")
_ESTIMATE = re.compile(r"^\s*;\s*estimated_s\s*:\s*([0-9.eE+-]+)")
# GRBL's pre-parse (protocol_main_loop, grbl/protocol.c), scanned left to right: a "(" starts a comment
# that ends at the next ")" or, left open, at the end of the line (a ";" inside it ends nothing); a ";"
# outside one drops the rest of the line.
_COMMENT = re.compile(r"\([^)]*\)?|;.*", re.DOTALL)
# ... and of what is left: every character up to " " is thrown away, "/" (block delete, not
# supported) is ignored, a-z are upper-cased (ASCII only: GRBL compares bytes).
_KEEP = {c: None for c in range(0x21)} | {ord("/"): None} | {c: c - 32 for c in range(ord("a"), ord("z") + 1)}
INCH_MM = 25.4


def strip_comment(line: str) -> str:
    """``line`` without its ``( )`` and ``;`` comments, as GRBL 1.1 drops them (blanks kept).

    A ``( )`` comment may sit anywhere, hold a ``;`` or a ``(``, and run to the end of the line if it
    is never closed; a ``;`` outside one ends the line. One left-to-right scan, as protocol.c's.
    """
    if "(" in line or ";" in line:  # most lines hold no comment: skip the regular expression
        return _COMMENT.sub("", line)
    return line


def sendable(line: str) -> str:
    """What of ``line`` is sent to GRBL: exactly what GRBL 1.1 would keep of it ('' if nothing).

    The characters ``protocol_main_loop`` (grbl/protocol.c) puts into its line buffer: no comments,
    nothing up to ``' '`` (blanks, tabs, control characters), no ``/``, ``a``-``z`` upper-cased,
    everything else as it is (a ``%`` or a stray ``)`` stays, for GRBL to refuse). Sending this rather
    than the raw line saves room in GRBL's 128-byte RX buffer, and keeps a ``?``, ``!`` or ``~`` inside a
    comment off the wire (GRBL's serial interrupt would take it as a real-time command). ``line`` is
    one line, without its end; GRBL's own 79-character limit is not applied here (the callers check
    ``len``). Characters above 0x7F are kept (a real GRBL never sees them as text) so that callers can
    refuse them.
    """
    return strip_comment(line).translate(_KEEP)


def parse_line(line: str) -> tuple[list[tuple[str, float]], str | None]:
    """The words of one line, and what of it could not be read.

    Returns
    -------
    words : list of (str, float)
        ``(letter, value)`` in order, letters upper case; every readable word, even on a line
        that also holds something unreadable.
    error : str or None
        ``"cannot read '...'"`` with the unreadable rest (as sent: upper case, no blanks), or None
        (GRBL would answer ``error:1`` or ``error:2`` to such a line).
    """
    code = sendable(line)
    if not code:
        return [], None
    words = [(a, float(b)) for a, b in _WORD.findall(code)]
    if _LINE.fullmatch(code):
        return words, None
    return words, f"cannot read {_WORD.sub('', code).strip()!r}"


def operation(line: str) -> str | None:
    """The section a ``; op: NAME`` comment starts (lower case), or None."""
    m = _OP.search(line)
    return m.group(1).lower() if m else None


def estimated_seconds(line: str) -> float | None:
    """The job's time estimate if ``line`` is the ``; estimated_s: SECONDS`` header that
    :mod:`fabricate.gcode` writes, else None (also for a value that is not a number)."""
    m = _ESTIMATE.match(line)
    if m is None:
        return None
    try:
        return float(m.group(1))
    except ValueError:
        return None


def waits_for_planner(words) -> bool:
    """Whether GRBL empties its planner before this line runs: a laser-state change (M3, M4, M5),
    a program end (M2, M30) or a dwell (G4)."""
    return any((w == "M" and v in (2, 3, 4, 5, 30)) or (w == "G" and v == 4) for w, v in words)


def has_axes(words) -> bool:
    """Whether the line names a target (an X, Y or Z word)."""
    return any(w in "XYZ" for w, _ in words)


@dataclass
class ModalState:
    """Where the machine is and what the program has set, after the lines read so far."""

    motion: int | None = None   # 0, 1, 2, 3 for G0..G3; None before any motion word
    mm: bool = True             # G21 (False: G20)
    absolute: bool = True       # G90 (False: G91)
    feed: float | None = None   # F as written
    power: float | None = None  # S
    spindle: int = 5            # 3, 4 or 5 for M3, M4, M5
    position: list = field(default_factory=lambda: [0.0, 0.0, 0.0])  # X, Y, Z in mm, absolute

    @property
    def laser_on(self) -> bool:
        return self.spindle in (3, 4)

    @property
    def feed_mm_min(self) -> float | None:
        return None if self.feed is None else self.feed * (1.0 if self.mm else INCH_MM)


@dataclass(slots=True)
class Block:
    """One line as read: its words and the position it starts from (the state after it is the
    reader's :attr:`GcodeReader.state`)."""

    number: int
    text: str
    words: list
    error: str | None
    start: tuple            # (x, y, z) in mm before the line
    dwell: float | None     # G4's P, seconds

    def has(self, letter: str) -> bool:
        return any(w == letter for w, _ in self.words)


class GcodeReader:
    """Follows the modal state through a program, line by line.

    ``state`` is the state after the last line read: it is updated in place, so copy what must
    outlive the next line.
    """

    def __init__(self, state: ModalState | None = None):
        self.state = state or ModalState()

    def read(self, number: int, text: str) -> Block:
        """Read one line and apply it to :attr:`state`."""
        words, error = parse_line(text)
        s = self.state
        start = tuple(s.position)
        dwell = None
        axes = {}
        p = None
        dwelling = False
        for letter, v in words:
            if letter == "G":
                if v in (0, 1, 2, 3):
                    s.motion = int(v)
                elif v in (20, 21):
                    s.mm = v == 21
                elif v in (90, 91):
                    s.absolute = v == 90
                elif v == 4:
                    dwelling = True
            elif letter == "M":
                if v in (3, 4, 5):
                    s.spindle = int(v)
                elif v in (2, 30):
                    s.spindle, s.absolute = 5, True
            elif letter == "F":
                s.feed = v
            elif letter == "S":
                s.power = v
            elif letter == "P":
                p = v
            elif letter in "XYZ":
                axes["XYZ".index(letter)] = v
        if dwelling and p is not None:
            dwell = p
        if axes:
            # The units and distance mode of this line apply to its own coordinates.
            scale = 1.0 if s.mm else INCH_MM
            for i, v in axes.items():
                s.position[i] = v * scale if s.absolute else s.position[i] + v * scale
        return Block(number, text, words, error, start, dwell)

    def blocks(self, lines):
        """Read ``lines``: a program's text (numbered from 1) or ``(number, text)`` pairs."""
        if isinstance(lines, str):
            lines = enumerate(lines.splitlines(), start=1)
        for number, text in lines:
            yield self.read(number, text)


def parse_moves(text: str) -> dict:
    """The motion of a program: targets, feeds, rapid flags, laser state and synchronisations.

    Lines with a target before any motion word are left out (they are an error to the checker).

    Returns
    -------
    dict with ``points (n, 2)``, ``feed (n,)`` mm/min, ``rapid (n,)`` bool, ``laser (n,)`` bool
    (``M3`` or ``M4`` in effect), ``sync (n,)`` bool (a laser state change came just before the
    move), ``line (n,)`` int, ``op (n,)`` str (the ``; op:`` section).
    """
    reader = GcodeReader()
    s = reader.state
    sync, op = False, ""
    pts, feeds, rapids, lasers, syncs, lines, ops = [], [], [], [], [], [], []
    for b in reader.blocks(text):
        op = operation(b.text) or op
        if not b.words:
            continue
        if any(w == "M" and v in (3, 4, 5) for w, v in b.words):
            sync = True
        if (b.has("X") or b.has("Y")) and s.motion is not None:
            pts.append(s.position[:2])
            feeds.append(s.feed_mm_min or 0.0)
            rapids.append(s.motion == 0)
            lasers.append(s.laser_on)
            syncs.append(sync)
            lines.append(b.number)
            ops.append(op)
            sync = False
    return {"points": np.array(pts, float).reshape(-1, 2), "feed": np.array(feeds, float),
            "rapid": np.array(rapids, bool), "laser": np.array(lasers, bool),
            "sync": np.array(syncs, bool), "line": np.array(lines, int), "op": ops}
