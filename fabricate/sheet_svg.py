"""One sheet as SVG: millimetre units, one group and one colour per operation.

The document is the sheet itself (``width="600mm"``, ``viewBox`` in millimetres), so it opens true
size in Inkscape and LightBurn. Coordinates are written in SVG's frame (y down, origin top-left);
the sheet frame of the layout has y up, so y is flipped on output. Groups are Inkscape layers named
``cut``, ``score`` and ``engrave``; LightBurn maps the three stroke colours to three layers. Cut
paths are closed (``Z``) and unfilled, and show the nominal outline (LightBurn applies its own kerf
offset; the G-code applies ours).
"""
from __future__ import annotations

from xml.sax.saxutils import escape

import numpy as np

from geometry.files import atomic_write_text

COLOURS = {"cut": "#ff0000", "score": "#0000ff", "engrave": "#000000"}
STROKE_MM = 0.1


def _fmt(v: float) -> str:
    s = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _path(P, H, closed):
    P = np.asarray(P, float)
    # Python floats: formatting them is several times faster than numpy scalars
    pts = " ".join(f"{_fmt(x)},{_fmt(H - y)}" for x, y in zip(P[:, 0].tolist(), P[:, 1].tolist()))
    return f'<path d="M {pts}{" Z" if closed else ""}"/>'


def sheet_svg_text(arts, sheet, *, title: str = "") -> str:
    """SVG text of one sheet. ``arts``: placed :class:`fabricate.artwork.StripArt` (sheet frame)."""
    W, H = float(sheet[0]), float(sheet[1])
    out = ['<?xml version="1.0" encoding="UTF-8" standalone="no"?>',
           f'<svg xmlns="http://www.w3.org/2000/svg" '
           f'xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape" version="1.1" '
           f'width="{_fmt(W)}mm" height="{_fmt(H)}mm" viewBox="0 0 {_fmt(W)} {_fmt(H)}">',
           f"<title>{escape(title)}</title>"]
    for op in ("engrave", "score", "cut"):
        out.append(f'<g id="{op}" inkscape:groupmode="layer" inkscape:label="{op}" fill="none" '
                   f'stroke="{COLOURS[op]}" stroke-width="{STROKE_MM}" stroke-linecap="round" '
                   f'stroke-linejoin="round">')
        for art in arts:
            if op == "cut":
                out.append(_path(art.outline, H, True).replace("<path ", f'<path id="cut-{escape(art.key)}" ', 1))
            elif op == "score":
                out.extend(_path(s, H, False) for s in art.scores)
            else:
                out.extend(_path(s, H, False) for group in art.engraves for s in group)
        out.append("</g>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


def write_sheet_svg(path, arts, sheet, *, title: str = ""):
    """Write one sheet's SVG atomically; returns the path."""
    return atomic_write_text(path, sheet_svg_text(arts, sheet, title=title))
