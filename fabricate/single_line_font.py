"""A single-stroke font for engraved labels, built in code.

A laser draws a single-line glyph in one pass along its strokes, not by filling an outline, so a
label of a few characters takes a fraction of a second. Glyphs sit on a grid 6 units tall (the cap
height) and mostly 4 wide; curves are short polylines. Lower-case letters are drawn as small
capitals (0.7 of the cap height) so labels like ``h3`` and ``H3`` stay distinct. Characters
without a glyph are drawn as ``?``.
"""
from __future__ import annotations

import math

import numpy as np

CAP = 6.0        # cap height in grid units
SMALL = 0.7      # small capitals for lower-case letters, relative to the cap height
GAP = 1.2        # space between glyphs, grid units

# Each glyph: strokes separated by "|", points "x,y" separated by spaces (grid units, y up).
_GLYPHS = {
    "A": "0,0 2,6 4,0|0.7,2 3.3,2",
    "B": "0,0 0,6 3,6 4,5 4,4 3,3 0,3|3,3 4,2 4,1 3,0 0,0",
    "C": "4,1 3,0 1,0 0,1 0,5 1,6 3,6 4,5",
    "D": "0,0 0,6 2.5,6 4,4.5 4,1.5 2.5,0 0,0",
    "E": "4,0 0,0 0,6 4,6|0,3 3,3",
    "F": "0,0 0,6 4,6|0,3 3,3",
    "G": "4,5 3,6 1,6 0,5 0,1 1,0 3,0 4,1 4,3 2,3",
    "H": "0,0 0,6|4,0 4,6|0,3 4,3",
    "I": "1,0 3,0|2,0 2,6|1,6 3,6",
    "J": "0,1 1,0 2,0 3,1 3,6|2,6 4,6",
    "K": "0,0 0,6|4,6 0,2|1.3,3.3 4,0",
    "L": "0,6 0,0 4,0",
    "M": "0,0 0,6 2,3 4,6 4,0",
    "N": "0,0 0,6 4,0 4,6",
    "O": "1,0 3,0 4,1 4,5 3,6 1,6 0,5 0,1 1,0",
    "P": "0,0 0,6 3,6 4,5 4,4 3,3 0,3",
    "Q": "1,0 3,0 4,1 4,5 3,6 1,6 0,5 0,1 1,0|2.5,1.5 4,-0.5",
    "R": "0,0 0,6 3,6 4,5 4,4 3,3 0,3|2,3 4,0",
    "S": "4,5 3,6 1,6 0,5 0,4 1,3 3,3 4,2 4,1 3,0 1,0 0,1",
    "T": "0,6 4,6|2,6 2,0",
    "U": "0,6 0,1 1,0 3,0 4,1 4,6",
    "V": "0,6 2,0 4,6",
    "W": "0,6 1,0 2,4 3,0 4,6",
    "X": "0,0 4,6|0,6 4,0",
    "Y": "0,6 2,3 4,6|2,3 2,0",
    "Z": "0,6 4,6 0,0 4,0",
    "0": "1,0 3,0 4,1 4,5 3,6 1,6 0,5 0,1 1,0|0.5,0.8 3.5,5.2",
    "1": "1,5 2,6 2,0|1,0 3,0",
    "2": "0,5 1,6 3,6 4,5 4,4 0,0 4,0",
    "3": "0,5 1,6 3,6 4,5 4,4 3,3 1.5,3|3,3 4,2 4,1 3,0 1,0 0,1",
    "4": "3,0 3,6 0,2 4,2",
    "5": "4,6 0,6 0,3.5 3,3.5 4,2.5 4,1 3,0 1,0 0,1",
    "6": "4,5 3,6 1,6 0,5 0,1 1,0 3,0 4,1 4,2.5 3,3.5 0,3.5",
    "7": "0,6 4,6 1.5,0",
    "8": "1,3 0,4 0,5 1,6 3,6 4,5 4,4 3,3 1,3 0,2 0,1 1,0 3,0 4,1 4,2 3,3",
    "9": "0,1 1,0 3,0 4,1 4,5 3,6 1,6 0,5 0,3.5 1,2.5 4,2.5",
    "-": "0.5,3 3.5,3",
    "+": "0.5,3 3.5,3|2,1.5 2,4.5",
    "=": "0.5,2 3.5,2|0.5,4 3.5,4",
    ".": "0.8,0 1.2,0 1.2,0.4 0.8,0.4 0.8,0",
    ",": "1.2,0.4 1.2,0 0.6,-1",
    ":": "0.8,0 1.2,0 1.2,0.4 0.8,0.4 0.8,0|0.8,3 1.2,3 1.2,3.4 0.8,3.4 0.8,3",
    "/": "0,0 4,6",
    "\\": "0,6 4,0",
    "_": "0,0 4,0",
    "|": "1,-1 1,7",
    "(": "2,-1 1,0.5 1,5.5 2,7",
    ")": "0,-1 1,0.5 1,5.5 0,7",
    "[": "2,-1 1,-1 1,7 2,7",
    "]": "0,-1 1,-1 1,7 0,7",
    "<": "4,5 0,3 4,1",
    ">": "0,5 4,3 0,1",
    "#": "1,0 1.5,6|2.5,0 3,6|0,2 4,2|0,4 4,4",
    "*": "2,1.5 2,4.5|0.7,2.2 3.3,3.8|0.7,3.8 3.3,2.2",
    "'": "1,6 1,4.5",
    '"': "0.5,6 0.5,4.5|1.5,6 1.5,4.5",
    "!": "1,6 1,2|0.8,0 1.2,0 1.2,0.4 0.8,0.4 0.8,0",
    "?": "0,5 1,6 3,6 4,5 4,4 2,3 2,1.8|1.8,0 2.2,0 2.2,0.4 1.8,0.4 1.8,0",
    "~": "0,3 1,4 3,2 4,3",
    "^": "0,4 2,6 4,4",
    "%": "0,0 4,6|0,5 1,6 0,6 0,5|3,0 4,1 4,0 3,0",
    "&": "4,0 0.8,4.3 0.8,5.3 1.5,6 2.5,6 3,5.3 3,4.6 0.3,2.3 0.3,0.8 1,0 2.3,0 4,2.5",
    "@": "3,2 3,4 1.5,4 1,3 1.5,2 3,2 4,2.5 4,5 3,6 1,6 0,5 0,1 1,0 3.5,0",
    "$": "4,5 3,5.5 1,5.5 0,4.5 1,3 3,3 4,1.5 3,0.5 1,0.5 0,1|2,-0.5 2,6.5",
    " ": "",
}


def _parse(spec: str):
    strokes = []
    for part in spec.split("|"):
        pts = [tuple(float(v) for v in p.split(",")) for p in part.split()]
        if len(pts) >= 2:
            strokes.append(np.array(pts))
    return strokes


_STROKES = {ch: _parse(spec) for ch, spec in _GLYPHS.items()}
_WIDTH = {ch: (max(float(s[:, 0].max()) for s in st) if st else 2.5) for ch, st in _STROKES.items()}
_WIDTH[" "] = 2.5


def supported_characters() -> str:
    """Every character with its own glyph (lower-case letters are drawn as small capitals)."""
    return "".join(sorted(_GLYPHS)) + "abcdefghijklmnopqrstuvwxyz"


def _glyph(ch: str):
    """Strokes and advance width of one character, in grid units (cap height ``CAP``)."""
    if ch in _STROKES:
        return _STROKES[ch], _WIDTH[ch], 1.0
    up = ch.upper()
    if ch.islower() and up in _STROKES:
        return _STROKES[up], _WIDTH[up], SMALL
    return _STROKES["?"], _WIDTH["?"], 1.0


def text_width(text: str, height: float) -> float:
    """Width of ``text`` drawn with cap height ``height`` (same units as ``height``)."""
    s = height / CAP
    total = 0.0
    for k, ch in enumerate(text):
        _, w, scale = _glyph(ch)
        total += w * scale + (GAP if k < len(text) - 1 else 0.0)
    return total * s


def text_polylines(text: str, height: float, *, origin=(0.0, 0.0), angle: float = 0.0,
                   anchor: str = "left") -> list:
    """The strokes of ``text`` as polylines.

    Parameters
    ----------
    text : str
    height : float
        Cap height, millimetres.
    origin : (2,) float
        Where the anchor point goes.
    angle : float
        Direction of the baseline, radians counter-clockwise from +x.
    anchor : {"left", "center"}
        ``"left"``: origin is the left end of the baseline. ``"center"``: origin is the middle of
        the text's box (half the width along the baseline, half the cap height up).

    Returns
    -------
    list of (k, 2) float
        One polyline per stroke, in drawing order (left to right).
    """
    s = height / CAP
    pen = 0.0
    local = []
    for ch in text:
        strokes, w, scale = _glyph(ch)
        for st in strokes:
            local.append(np.column_stack([pen + st[:, 0] * scale, st[:, 1] * scale]) * s)
        pen += (w * scale + GAP)
    if anchor == "center":
        shift = np.array([text_width(text, height) / 2.0, height / 2.0])
    elif anchor == "left":
        shift = np.zeros(2)
    else:
        raise ValueError(f"anchor must be 'left' or 'center', not {anchor!r}")
    c, si = math.cos(angle), math.sin(angle)
    R = np.array([[c, -si], [si, c]])
    o = np.asarray(origin, float)
    return [(p - shift) @ R.T + o for p in local]
