"""One sheet as DXF (ezdxf): units millimetres, layers ``cut``, ``score`` and ``engrave``.

Cuts are closed LWPOLYLINEs, scores and labels open ones, all in the sheet frame (y up, origin at
the sheet's bottom-left corner), nominal outlines (no kerf offset).

ezdxf builds the document (header, tables, layers, objects); the entities are written as text
in exactly the tags ezdxf itself writes for an LWPOLYLINE of plain vertices (handle, owner,
layer, count, flags, then the 10/20 pairs), because building and exporting thousands of small
label strokes as ezdxf objects took most of the layout's time (about 0.4 ms per entity).
:func:`sheet_dxf_document` builds the same drawing as ezdxf objects; the tests compare the two.
"""
from __future__ import annotations

import io

import ezdxf
import numpy as np
from ezdxf import units

from geometry.files import atomic_path

LAYER_COLOURS = {"cut": 1, "score": 5, "engrave": 7}   # ACI: red, blue, white/black
_EMPTY_ENTITIES = "  0\nSECTION\n  2\nENTITIES\n  0\nENDSEC\n"


def _new_document(sheet, title):
    doc = ezdxf.new("R2010", setup=False)
    doc.units = units.MM
    doc.header["$MEASUREMENT"] = 1        # metric
    doc.header["$EXTMIN"] = (0.0, 0.0, 0.0)
    doc.header["$EXTMAX"] = (float(sheet[0]), float(sheet[1]), 0.0)
    for name, colour in LAYER_COLOURS.items():
        doc.layers.add(name, color=colour)
    if title:
        doc.header["$PROJECTNAME"] = title[:250]
    return doc


def _polylines(arts):
    """(layer, points, closed) of every entity, in drawing order."""
    for art in arts:
        yield "cut", art.outline, True
        for s in art.scores:
            yield "score", s, False
        for group in art.engraves:
            for s in group:
                yield "engrave", s, False


def sheet_dxf_document(arts, sheet, *, title: str = ""):
    """An ezdxf document of one sheet (the same drawing :func:`sheet_dxf_text` writes)."""
    doc = _new_document(sheet, title)
    msp = doc.modelspace()
    for layer, P, closed in _polylines(arts):
        msp.add_lwpolyline([tuple(map(float, p)) for p in P], close=closed,
                           dxfattribs={"layer": layer})
    return doc


def sheet_dxf_text(arts, sheet, *, title: str = "") -> str:
    """DXF text of one sheet."""
    doc = _new_document(sheet, title)
    owner = doc.modelspace().layout_key
    handles = doc.entitydb.handles
    first = int(handles.next(), 16)
    chunks = []
    n = 0
    for layer, P, closed in _polylines(arts):
        P = np.asarray(P, float).reshape(-1, 2)
        if not len(P):           # ezdxf does not export a polyline without vertices
            continue
        # str(float) is what ezdxf's tag writer ("%s") prints for each coordinate
        xy = " 10\n" + "\n 10\n".join(
            f"{x}\n 20\n{y}" for x, y in zip(P[:, 0].tolist(), P[:, 1].tolist()))
        chunks.append(f"  0\nLWPOLYLINE\n  5\n{first + n:X}\n330\n{owner}\n100\nAcDbEntity\n"
                      f"  8\n{layer}\n100\nAcDbPolyline\n 90\n{len(P)}\n 70\n{int(closed)}\n"
                      f"{xy}\n")
        n += 1
    handles.reset("%X" % (first + n))
    stream = io.StringIO()
    doc.write(stream)
    text = stream.getvalue()
    at = text.index(_EMPTY_ENTITIES) + len(_EMPTY_ENTITIES) - len("  0\nENDSEC\n")
    return text[:at] + "".join(chunks) + text[at:]


def write_sheet_dxf(path, arts, sheet, *, title: str = ""):
    """Write one sheet's DXF atomically; returns the path."""
    text = sheet_dxf_text(arts, sheet, title=title)
    with atomic_path(path) as tmp:
        # as ezdxf's own save: text mode, UTF-8 for R2007 and newer, its escape for the rest
        with open(tmp, "wt", encoding="utf-8", errors="dxfreplace") as f:
            f.write(text)
    return path
