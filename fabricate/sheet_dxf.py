"""One sheet as DXF (ezdxf): units millimetres, layers ``cut``, ``score`` and ``engrave``.

Cuts are closed LWPOLYLINEs, scores and labels open ones, all in the sheet frame (y up, origin at
the sheet's bottom-left corner), nominal outlines (no kerf offset).
"""
from __future__ import annotations

import ezdxf
from ezdxf import units

from geometry.files import atomic_path

LAYER_COLOURS = {"cut": 1, "score": 5, "engrave": 7}   # ACI: red, blue, white/black


def sheet_dxf_document(arts, sheet, *, title: str = ""):
    """An ezdxf document of one sheet."""
    doc = ezdxf.new("R2010", setup=False)
    doc.units = units.MM
    doc.header["$MEASUREMENT"] = 1        # metric
    doc.header["$EXTMIN"] = (0.0, 0.0, 0.0)
    doc.header["$EXTMAX"] = (float(sheet[0]), float(sheet[1]), 0.0)
    for name, colour in LAYER_COLOURS.items():
        doc.layers.add(name, color=colour)
    msp = doc.modelspace()
    for art in arts:
        msp.add_lwpolyline([tuple(map(float, p)) for p in art.outline], close=True,
                           dxfattribs={"layer": "cut"})
        for s in art.scores:
            msp.add_lwpolyline([tuple(map(float, p)) for p in s], dxfattribs={"layer": "score"})
        for group in art.engraves:
            for s in group:
                msp.add_lwpolyline([tuple(map(float, p)) for p in s], dxfattribs={"layer": "engrave"})
    if title:
        doc.header["$PROJECTNAME"] = title[:250]
    return doc


def write_sheet_dxf(path, arts, sheet, *, title: str = ""):
    """Write one sheet's DXF atomically; returns the path."""
    doc = sheet_dxf_document(arts, sheet, title=title)
    with atomic_path(path) as tmp:
        doc.saveas(tmp)
    return path
