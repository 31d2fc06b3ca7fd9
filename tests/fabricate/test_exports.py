"""SVG, DXF, PDF and PNG of laid-out sheets: they parse back, render, and hold the true geometry.

Truths: the analytic areas of the fixture strips (a rigid placement keeps them), librsvg's own
rendering of the SVG, ezdxf reading the DXF, and the PDF's byte offsets and page sizes in points.
"""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import cv2
import ezdxf
import numpy as np
import pytest
from shapely.geometry import Polygon

from fabricate.layout import layout_job
from fabricate.sheet_pdf import PAPERS, PT_PER_MM, tile_plan
from tests.fabricate.strip_fixtures import arc_strip, strips_document, wavy_strip

SHEET = (400.0, 300.0)
SVG_NS = {"svg": "http://www.w3.org/2000/svg"}


@pytest.fixture(scope="module")
def laid_out(tmp_path_factory):
    root = tmp_path_factory.mktemp("layout")
    strips = [arc_strip(500.0, 15.0, 30.0, sid="h0", pitch=15.0),
              arc_strip(520.0, 15.0, 28.0, sid="h1", pitch=15.0),
              wavy_strip(300.0, 12.0, 6.0, 300.0, sid="v0", family="v", partner="h", pitch=12.0),
              wavy_strip(250.0, 20.0, 4.0, 200.0, sid="v1", family="v", partner="h", pitch=20.0,
                         closed=True),
              wavy_strip(520.0, 14.0, 3.0, 400.0, sid="h2", pitch=14.0)]   # longer than the sheet
    (root / "strips.json").write_text(json.dumps(strips_document(strips)))
    summary = layout_job(root / "strips.json", root / "sheets", sheet=SHEET, margin=5.0,
                         spacing=3.0, material="card", paper="a4", job_name="exports test")
    return root / "sheets", summary, {s["id"]: s for s in strips}


def _sheet_parts(summary, k):
    return summary["sheets"][k]["parts"]


def _svg_cut_polygons(path):
    root = ET.parse(path).getroot()
    H = float(root.get("height").removesuffix("mm"))
    polys = []
    for g in root.findall("svg:g", SVG_NS):
        if g.get("id") != "cut":
            continue
        for p in g.findall("svg:path", SVG_NS):
            d = p.get("d")
            assert d.startswith("M ") and d.endswith(" Z")
            pts = np.array([[float(v) for v in xy.split(",")] for xy in d[2:-2].split()])
            pts[:, 1] = H - pts[:, 1]
            polys.append(Polygon(pts))
    return polys


def test_every_strip_appears_exactly_once(laid_out):
    out, summary, strips = laid_out
    ids = [p["strip"] for s in summary["sheets"] for p in s["parts"]]
    pieces = [p["id"] for s in summary["sheets"] for p in s["parts"]]
    assert sorted(set(ids)) == sorted(strips)
    assert len(pieces) == len(set(pieces))
    assert "h2" in summary["split"]
    assert sum(1 for i in ids if i == "h2") >= 2
    layout = json.loads((out / "layout.json").read_text())
    assert layout["sheet_count"] == summary["sheet_count"] == len(layout["sheets"])


def test_svg_is_true_size_with_three_layers_and_closed_cuts(laid_out):
    out, summary, strips = laid_out
    total = 0.0
    for k, s in enumerate(summary["sheets"]):
        path = out / s["files"]["svg"]
        root = ET.parse(path).getroot()
        assert root.get("width") == "400mm" and root.get("height") == "300mm"
        assert root.get("viewBox") == "0 0 400 300"
        groups = {g.get("id"): g for g in root.findall("svg:g", SVG_NS)}
        assert set(groups) == {"cut", "score", "engrave"}
        assert len({g.get("stroke") for g in groups.values()}) == 3
        assert all(g.get("fill") == "none" for g in groups.values())
        polys = _svg_cut_polygons(path)
        assert len(polys) == len(_sheet_parts(summary, k))
        for p in polys:
            x0, y0, x1, y1 = p.bounds
            assert x0 >= 5 - 1e-3 and y0 >= 5 - 1e-3 and x1 <= 395 + 1e-3 and y1 <= 295 + 1e-3
        for i in range(len(polys)):
            for j in range(i + 1, len(polys)):
                assert polys[i].distance(polys[j]) >= 3.0 - 2e-3
        total += sum(p.area for p in polys)
    # rigid placement keeps the (analytic, polyline) areas of all strips, split pieces included
    expected = sum(Polygon(s["outline2d"]).area for s in strips.values())
    assert total == pytest.approx(expected, rel=1e-4)


@pytest.mark.skipif(shutil.which("rsvg-convert") is None, reason="librsvg's rsvg-convert not installed")
def test_svg_renders_with_librsvg_at_true_size(laid_out, tmp_path):
    out, summary, _ = laid_out
    svg = out / summary["sheets"][0]["files"]["svg"]
    png = tmp_path / "render.png"
    # 254 dpi: ten pixels per millimetre, so the 0.1 mm strokes cover a pixel
    subprocess.run(["rsvg-convert", "--dpi-x", "254", "--dpi-y", "254", "-b", "white",
                    "-o", str(png), str(svg)], check=True, timeout=60)
    img = cv2.imread(str(png)).astype(int)
    assert img.shape[:2] == (3000, 4000)
    b, g, r = img[:, :, 0], img[:, :, 1], img[:, :, 2]
    red = (r - g > 60) & (r - b > 60)
    blue = (b - r > 60) & (b - g > 60)
    assert red.sum() > 2000 and blue.sum() > 200
    # the red pixels lie on the cut outlines
    from shapely.geometry import MultiPolygon, Point
    rings = MultiPolygon(_svg_cut_polygons(svg)).boundary
    ys, xs = np.nonzero(red)
    sample = np.random.default_rng(0).choice(len(xs), size=min(300, len(xs)), replace=False)
    d = [rings.distance(Point((xs[i] + 0.5) / 10, 300 - (ys[i] + 0.5) / 10)) for i in sample]
    assert max(d) < 0.2


def test_dxf_reads_back_in_millimetres_with_layers_and_closed_cuts(laid_out):
    out, summary, strips = laid_out
    total = 0.0
    for k, s in enumerate(summary["sheets"]):
        doc = ezdxf.readfile(out / s["files"]["dxf"])
        assert doc.units == 4          # millimetres
        names = {layer.dxf.name for layer in doc.layers}
        assert {"cut", "score", "engrave"} <= names
        msp = doc.modelspace()
        cuts = msp.query('LWPOLYLINE[layer=="cut"]')
        assert len(cuts) == len(_sheet_parts(summary, k))
        assert all(c.closed for c in cuts)
        assert len(msp.query('LWPOLYLINE[layer=="score"]')) > 0
        assert len(msp.query('LWPOLYLINE[layer=="engrave"]')) > 0
        total += sum(Polygon([p[:2] for p in c.get_points()]).area for c in cuts)
    expected = sum(Polygon(s["outline2d"]).area for s in strips.values())
    assert total == pytest.approx(expected, rel=1e-4)


def test_dxf_text_holds_the_same_entities_as_the_ezdxf_document(laid_out):
    """The fast DXF writer's entities equal, tag for tag, what ezdxf writes for the same drawing."""
    import io

    from fabricate.artwork import strip_artwork
    from fabricate.sheet_dxf import sheet_dxf_document, sheet_dxf_text
    from fabricate.nesting import split_strips

    _, _, strips = laid_out
    arts = [strip_artwork(p) for p in split_strips(list(strips.values()), sheet=SHEET)]
    stream = io.StringIO()
    sheet_dxf_document(arts, SHEET, title="t").write(stream)
    slow, fast = stream.getvalue(), sheet_dxf_text(arts, SHEET, title="t")

    def entities(text):
        at = text.index("ENTITIES")
        return text[at:text.index("ENDSEC", at)]

    assert entities(fast) == entities(slow)
    assert entities(fast).count("LWPOLYLINE") == sum(
        1 + len(a.scores) + sum(len(g) for g in a.engraves) for a in arts)
    doc = ezdxf.read(io.StringIO(fast))
    assert not doc.audit().has_errors
    assert doc.header["$HANDSEED"] == ezdxf.read(io.StringIO(slow)).header["$HANDSEED"]


def _pdf_objects(data: bytes):
    m = re.search(rb"startxref\s+(\d+)\s+%%EOF\s*$", data)
    assert m, "no startxref"
    xref = int(m.group(1))
    assert data[xref:xref + 4] == b"xref"
    head = re.match(rb"xref\s+0\s+(\d+)\s+", data[xref:])
    n = int(head.group(1))
    table = data[xref + head.end():]
    entries = [table[i * 20:(i + 1) * 20] for i in range(n)]
    offsets = {}
    for num, e in enumerate(entries):
        if num == 0:
            assert e.endswith(b"f \n") or e.endswith(b"f\r\n")
            continue
        off = int(e[:10])
        assert data[off:].startswith(f"{num} 0 obj".encode()), f"xref of object {num} is off"
        offsets[num] = off
    assert re.search(rf"/Size {n}\b".encode(), data)
    return offsets


def test_pdf_structure_and_true_scale(laid_out):
    out, summary, _ = laid_out
    data = (out / "sheets.pdf").read_bytes()
    assert data.startswith(b"%PDF-1.")
    offsets = _pdf_objects(data)
    # every stream's /Length is exact
    for m in re.finditer(rb"<< /Length (\d+) >>\nstream\n", data):
        length = int(m.group(1))
        assert data[m.end() + length:m.end() + length + 10] == b"\nendstream"
    plan = tile_plan(SHEET, "a4")
    pages = re.findall(rb"/Type /Page\b", data)
    count = int(re.search(rb"/Count (\d+)", data).group(1))
    assert count == len(pages) == plan["columns"] * plan["rows"] * summary["sheet_count"]
    w, h = PAPERS["a4"]
    if plan["landscape"]:
        w, h = h, w
    box = re.search(rb"/MediaBox \[0 0 ([\d.]+) ([\d.]+)\]", data)
    assert float(box.group(1)) == pytest.approx(w * 72 / 25.4, abs=0.01)
    assert float(box.group(2)) == pytest.approx(h * 72 / 25.4, abs=0.01)
    # drawing units are millimetres: the page matrix scales by exactly 72/25.4
    k = re.search(rb"([\d.]+) 0 0 ([\d.]+) 0 0 cm", data)
    assert float(k.group(1)) == pytest.approx(PT_PER_MM, rel=1e-8)
    # the scale bar: a 100 mm line with 11 ticks 10 mm apart, on every page
    bars = re.findall(rb"([\d.]+) ([\d.]+) m ([\d.]+) \2 l S", data)
    hundred = [b for b in bars if abs(float(b[2]) - float(b[0]) - 100.0) < 1e-6]
    assert len(hundred) >= count
    assert len(offsets) > 2 * count


def test_pdf_tiles_cover_the_sheet_on_letter():
    plan = tile_plan((600.0, 400.0), "letter")
    cw, ch = plan["tile_mm"]
    sx, sy = plan["step_mm"]
    # the last tile reaches the far edges
    assert (plan["columns"] - 1) * sx + cw >= 600.0 and (plan["rows"] - 1) * sy + ch >= 400.0
    # one tile fewer would not
    assert (plan["columns"] - 2) * sx + cw < 600.0 or (plan["rows"] - 2) * sy + ch < 400.0
    assert plan["page_mm"] in ((215.9, 279.4), (279.4, 215.9))


def test_png_preview_at_two_pixels_per_mm(laid_out):
    out, summary, _ = laid_out
    img = cv2.imread(str(out / summary["sheets"][0]["files"]["png"]))
    assert img.shape == (600, 800, 3)
    red = (img[:, :, 2] > 150) & (img[:, :, 1] < 100) & (img[:, :, 0] < 100)
    assert red.sum() > 500
