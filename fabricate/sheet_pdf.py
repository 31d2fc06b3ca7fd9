"""Sheets as a PDF for printing on paper: true scale, tiled onto A4 or Letter pages.

A sheet larger than the paper is split into tiles that overlap by ``OVERLAP`` mm. Every page
carries registration marks (circle and cross) at the corners of its tile's cell: the same sheet
points appear on the neighbouring pages, so laying one page's marks over the other's joins them
exactly. A 100 mm scale bar with 10 mm ticks on every page checks the printer's scale (print at
"actual size", not "fit to page"). Everything, labels included, is vector paths drawn with the
single-line font, so the PDF needs no fonts at all.

The PDF is written here directly (PDF 1.4, uncompressed content streams, a classic cross-reference
table): no PDF library is among the dependencies and the subset needed is small.
"""
from __future__ import annotations

import math

import numpy as np

from geometry.errors import InputError
from geometry.files import atomic_write_bytes

from .single_line_font import text_polylines

PAPERS = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}
PT_PER_MM = 72.0 / 25.4
PAGE_MARGIN = 10.0      # unprintable border most printers need, mm
BAND = 16.0             # strip at the page's foot for the scale bar and the tile's name, mm
OVERLAP = 10.0          # tiles overlap by this much so pages can be glued, mm
MARK_R = 3.0            # registration circle radius, mm

RGB = {"cut": (1, 0, 0), "score": (0, 0, 1), "engrave": (0, 0, 0)}


def _n(v: float) -> str:
    s = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


class _Writer:
    """Minimal PDF object writer: numbered objects, one xref table, a trailer."""

    def __init__(self):
        self.objects: list[bytes | None] = []

    def reserve(self) -> int:
        self.objects.append(None)
        return len(self.objects)

    def set(self, num: int, body: str | bytes):
        self.objects[num - 1] = body.encode("latin-1") if isinstance(body, str) else body

    def add(self, body) -> int:
        num = self.reserve()
        self.set(num, body)
        return num

    def add_stream(self, data: bytes, extra: str = "") -> int:
        head = f"<< /Length {len(data)}{(' ' + extra) if extra else ''} >>\nstream\n".encode("latin-1")
        return self.add(head + data + b"\nendstream")

    def tobytes(self, root: int, info: int | None = None) -> bytes:
        out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
        offsets = []
        for i, body in enumerate(self.objects, start=1):
            if body is None:
                raise RuntimeError(f"PDF object {i} was reserved but never written")
            offsets.append(len(out))
            out += f"{i} 0 obj\n".encode("latin-1") + body + b"\nendobj\n"
        xref = len(out)
        out += f"xref\n0 {len(self.objects) + 1}\n0000000000 65535 f \n".encode("latin-1")
        for off in offsets:
            out += f"{off:010d} 00000 n \n".encode("latin-1")
        trailer = f"<< /Size {len(self.objects) + 1} /Root {root} 0 R"
        if info:
            trailer += f" /Info {info} 0 R"
        out += f"trailer\n{trailer} >>\nstartxref\n{xref}\n%%EOF\n".encode("latin-1")
        return bytes(out)


def _polyline(P, close=False) -> str:
    v = [_n(x) for x in np.asarray(P, float).ravel().tolist()]   # Python floats format faster
    pts = [f"{x} {y}" for x, y in zip(v[0::2], v[1::2])]
    return pts[0] + " m" + "".join(f" {p} l" for p in pts[1:]) + (" h S" if close else " S")


def _art_paths(art) -> dict:
    """Each operation's path operators of one placed strip (the same on every tile it reaches)."""
    return {"cut": [_polyline(art.outline, close=True)],
            "score": [_polyline(s) for s in art.scores],
            "engrave": [_polyline(s) for grp in art.engraves for s in grp]}


def _text(s: str, h: float, x: float, y: float) -> list:
    return [_polyline(p) for p in text_polylines(s, h, origin=(x, y))]


def _registration_mark(x: float, y: float) -> list:
    k = 0.5523 * MARK_R     # cubic Bezier handle for a quarter circle
    r = MARK_R
    circle = (f"{_n(x + r)} {_n(y)} m "
              f"{_n(x + r)} {_n(y + k)} {_n(x + k)} {_n(y + r)} {_n(x)} {_n(y + r)} c "
              f"{_n(x - k)} {_n(y + r)} {_n(x - r)} {_n(y + k)} {_n(x - r)} {_n(y)} c "
              f"{_n(x - r)} {_n(y - k)} {_n(x - k)} {_n(y - r)} {_n(x)} {_n(y - r)} c "
              f"{_n(x + k)} {_n(y - r)} {_n(x + r)} {_n(y - k)} {_n(x + r)} {_n(y)} c S")
    L = 2.2 * r
    return [circle, f"{_n(x - L)} {_n(y)} m {_n(x + L)} {_n(y)} l S",
            f"{_n(x)} {_n(y - L)} m {_n(x)} {_n(y + L)} l S"]


def tile_plan(sheet, paper: str = "a4") -> dict:
    """How a sheet is tiled: page size, orientation, tile size, step and counts."""
    try:
        pw, ph = PAPERS[paper.lower()]
    except KeyError:
        raise InputError(f"unknown paper {paper!r}", hint=f"choose one of {', '.join(PAPERS)}") from None
    W, H = float(sheet[0]), float(sheet[1])
    best = None
    for landscape in (False, True):
        w, h = (ph, pw) if landscape else (pw, ph)
        cw, ch = w - 2 * PAGE_MARGIN, h - 2 * PAGE_MARGIN - BAND
        sx, sy = cw - OVERLAP, ch - OVERLAP
        nx = max(1, math.ceil((W - OVERLAP) / sx)) if W > cw else 1
        ny = max(1, math.ceil((H - OVERLAP) / sy)) if H > ch else 1
        cand = {"paper": paper.lower(), "page_mm": (w, h), "landscape": landscape,
                "tile_mm": (cw, ch), "step_mm": (sx, sy), "columns": nx, "rows": ny}
        if best is None or nx * ny < best["columns"] * best["rows"]:
            best = cand
    return best


def _page_content(arts, sheet, plan, col, row, title, paths=None) -> bytes:
    W, H = sheet
    cw, ch = plan["tile_mm"]
    sx, sy = plan["step_mm"]
    x0, y0 = col * sx, row * sy
    ox, oy = PAGE_MARGIN, PAGE_MARGIN + BAND        # where the tile's corner is on the page, mm
    k = f"{PT_PER_MM:.9f}"   # points per millimetre: written in full, the scale is the point
    ops = [f"{k} 0 0 {k} 0 0 cm", "1 J 1 j"]
    # the tile's artwork, clipped to the tile
    ops += ["q", f"{_n(ox)} {_n(oy)} {_n(cw)} {_n(ch)} re W n",
            f"1 0 0 1 {_n(ox - x0)} {_n(oy - y0)} cm", "0.2 w", "0.6 G",
            f"0 0 {_n(W)} {_n(H)} re S"]
    # only the strips that reach into this tile (the clip hides the rest anyway)
    arts = [a for a in arts
            if a.outline[:, 0].max() >= x0 and a.outline[:, 0].min() <= x0 + cw
            and a.outline[:, 1].max() >= y0 and a.outline[:, 1].min() <= y0 + ch]
    paths = {} if paths is None else paths     # id(art) -> _art_paths(art), shared by tiles
    for a in arts:
        if id(a) not in paths:
            paths[id(a)] = _art_paths(a)
    for op in ("engrave", "score", "cut"):
        r, g, b = RGB[op]
        ops.append(f"{r} {g} {b} RG")
        for a in arts:
            ops += paths[id(a)][op]
    ops.append("Q")
    # registration marks at the corners of this tile's cell (shared with the neighbours)
    ops += ["0 0 0 RG", "0.15 w"]
    for cx in (x0, x0 + sx):
        for cy in (y0, y0 + sy):
            if cx <= W + 1e-9 and cy <= H + 1e-9:
                ops += _registration_mark(ox + cx - x0, oy + cy - y0)
    # thin frame of the tile
    ops += ["0.7 G", "0.1 w", f"{_n(ox)} {_n(oy)} {_n(cw)} {_n(ch)} re S", "0 G"]
    # scale bar: 100 mm with 10 mm ticks, and the tile's name
    bar = min(100.0, 10.0 * math.floor((cw - 4.0) / 10.0))
    bx, by = ox, PAGE_MARGIN + 3.0
    ops += ["0.3 w", f"{_n(bx)} {_n(by)} m {_n(bx + bar)} {_n(by)} l S"]
    for k in range(int(round(bar / 10.0)) + 1):
        t = 3.0 if k % 5 == 0 else 1.5
        ops.append(f"{_n(bx + 10.0 * k)} {_n(by)} m {_n(bx + 10.0 * k)} {_n(by + t)} l S")
    ops += ["0.2 w"]
    ops += _text(f"{bar:.0f} MM - PRINT AT ACTUAL SIZE", 2.5, bx, by + 4.5)
    name = (f"{title}  tile {chr(65 + row) if row < 26 else row}{col + 1} "
            f"({plan['rows']} x {plan['columns']})")
    ops += _text(name[:70], 2.5, bx, by + 8.5)
    return ("\n".join(ops) + "\n").encode("latin-1")


def sheets_pdf_bytes(sheets, sheet, *, paper: str = "a4", title: str = "") -> bytes:
    """The PDF of all sheets, each tiled onto pages. ``sheets``: list of lists of placed StripArt."""
    plan = tile_plan(sheet, paper)
    w, h = plan["page_mm"]
    pdf = _Writer()
    catalog = pdf.reserve()
    pages = pdf.reserve()
    kids = []
    for s, arts in enumerate(sheets):
        paths = {}
        for row in range(plan["rows"] - 1, -1, -1):       # top row first, as one reads
            for col in range(plan["columns"]):
                label = f"{title} sheet {s + 1}" if title else f"sheet {s + 1}"
                content = pdf.add_stream(_page_content(arts, sheet, plan, col, row, label, paths))
                kids.append(pdf.add(
                    f"<< /Type /Page /Parent {pages} 0 R /MediaBox [0 0 {_n(w * PT_PER_MM)} "
                    f"{_n(h * PT_PER_MM)}] /Resources << >> /Contents {content} 0 R >>"))
    pdf.set(pages, f"<< /Type /Pages /Kids [{' '.join(f'{k} 0 R' for k in kids)}] /Count {len(kids)} >>")
    pdf.set(catalog, f"<< /Type /Catalog /Pages {pages} 0 R >>")
    safe = "".join(ch for ch in title if 32 <= ord(ch) < 127 and ch not in "()\\")
    info = pdf.add(f"<< /Title ({safe}) /Producer (Leafweave) >>")
    return pdf.tobytes(catalog, info)


def write_sheets_pdf(path, sheets, sheet, *, paper: str = "a4", title: str = ""):
    """Write ``sheets.pdf`` atomically; returns the tile plan."""
    atomic_write_bytes(path, sheets_pdf_bytes(sheets, sheet, paper=paper, title=title))
    return tile_plan(sheet, paper)
