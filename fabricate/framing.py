"""Frame a sheet: trace the outline of what its G-code will cut, with the laser off.

Before a cut the operator checks that the work lies on the material: the head drives around the
bounding box of the sheet's burning moves. The program is ``M5`` first (laser off), rapid to a
corner, then ``G1 ... S0`` around the box, and ``M5`` again: no line of it can fire the beam, even
in GRBL's laser mode (``$32=1``), where ``G1`` burns only with ``M3``/``M4`` and ``S`` above 0.

It is streamed by :func:`fabricate.cutting.cut_files` with ``laser=False``: the same controller
handshake and interlock watch as a cut (an open lid refuses it, a lid opened mid-frame holds it),
while the station's laser enable output stays off.
"""
from __future__ import annotations

from pathlib import Path

from geometry.errors import InputError
from geometry.files import atomic_write_text

from .cutting import cut_files, read_gcode
from .gcode_reader import GcodeReader

#: Tracing speed (mm/min): slow enough for the eye to follow the red dot or the head.
FRAME_FEED = 3000.0


def burn_extent(lines) -> tuple[float, float, float, float]:
    """``(xmin, ymin, xmax, ymax)`` of the moves that burn (laser on, power above 0, not rapid)."""
    reader = GcodeReader()
    xs, ys = [], []
    for block in reader.blocks(lines):
        state = reader.state  # after the line: its motion mode, laser and power
        if not (block.has("X") or block.has("Y")):
            continue
        if state.motion in (1, 2, 3) and state.laser_on and (state.power or 0) > 0:
            xs += [block.start[0], state.position[0]]
            ys += [block.start[1], state.position[1]]
    if not xs:
        raise InputError("the G-code burns nothing: there is no outline to frame")
    return min(xs), min(ys), max(xs), max(ys)


def frame_program(extent, *, feed: float = FRAME_FEED) -> list[str]:
    """The lines that trace ``extent`` (a box) with the laser off."""
    x0, y0, x1, y1 = extent
    corners = [(x1, y0), (x1, y1), (x0, y1), (x0, y0)]
    out = ["; frame: the outline of the sheet's cut, laser off", "G21G90", "M5S0",
           f"G0X{x0:.3f}Y{y0:.3f}"]
    out += [f"G1X{x:.3f}Y{y:.3f}F{feed:g}S0" for x, y in corners]
    out.append("M5S0")
    return out


def frame_sheet(gcode_path, out_path, *, port: str, io=None, listeners=(), control=None,
                io_map=None, io_device_id: int = 1) -> dict:
    """Write the frame of ``gcode_path`` to ``out_path`` and trace it on the controller at ``port``.

    Returns ``{"extent": [xmin, ymin, xmax, ymax], "lines": [...], "stream": cut_files' summary}``.
    Raises what :func:`cut_files` raises (a :class:`~geometry.errors.SafetyStop` for an open lid).
    """
    extent = burn_extent(read_gcode(gcode_path)["lines"])
    lines = frame_program(extent)
    atomic_write_text(Path(out_path), "\n".join(lines) + "\n")
    summary = cut_files([out_path], port=port, io=io, listeners=listeners, control=control,
                        io_map=io_map, io_device_id=io_device_id, laser=False)
    return {"extent": list(extent), "lines": lines, "stream": summary}
