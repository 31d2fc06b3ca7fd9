"""The layout stage on real strips: the Sophie face (with its corners) through the real pipeline.

``rig foliate`` cuts the face into 24 strips per family at 400 mm; the layout must place every
strip exactly once, never overlapping or closer than the spacing, inside the margin, and write
G-code that passes the strict checker. Utilisation is held to the level measured with the pocket
nesting: a regression floor. The issue's 70% is out of reach of any nesting of these whole strips:
sparrow, given two minutes on one endless strip with no sheet edges at all, packs them at 46.5%
(``bench/nest_reference.py``).
"""
from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from shapely.geometry import Polygon

from fabricate.gcode_check import check_gcode
from tests.shared_data import MESHES, needs_shared_meshes, shared_mesh

pytestmark = [pytest.mark.slow,
              needs_shared_meshes]


@pytest.fixture(scope="module")
def sophie_layout(tmp_path_factory):
    from fabricate.layout import layout_job
    from rig.foliating import foliate

    _, _, entry = shared_mesh("sophie_quad")
    out = tmp_path_factory.mktemp("sophie")
    foliate(MESHES / entry["file"], out, corners=entry["corners"], strips=24, size=400.0)
    summary = layout_job(out / "strips.json", out / "sheets", sheet=(600.0, 400.0), margin=5.0,
                         spacing=3.0, material="card")
    strips = json.loads((out / "strips.json").read_text())["strips"]
    return out / "sheets", summary, strips


def test_every_sophie_strip_is_placed_once_without_overlap(sophie_layout):
    sheets, summary, strips = sophie_layout
    placed = [p["strip"] for s in summary["sheets"] for p in s["parts"]]
    assert sorted(set(placed)) == sorted(s["id"] for s in strips)
    area = {s["id"]: Polygon(s["outline2d"]).area for s in strips}
    total = 0.0
    for s in summary["sheets"]:
        root = ET.parse(sheets / s["files"]["svg"]).getroot()
        cut = [g for g in root if g.get("id") == "cut"][0]
        polys = []
        for path in cut:
            d = path.get("d")
            P = np.array([[float(v) for v in xy.split(",")] for xy in d[2:-2].split()])
            polys.append(Polygon(P))
        for i, p in enumerate(polys):
            x0, y0, x1, y1 = p.bounds
            assert x0 >= 5 - 1e-3 and y0 >= 5 - 1e-3 and x1 <= 595 + 1e-3 and y1 <= 395 + 1e-3
            for q in polys[i + 1:]:
                assert p.distance(q) >= 3.0 - 2e-3
        total += sum(p.area for p in polys)
    assert total == pytest.approx(sum(area.values()), rel=1e-4)


def test_sophie_gcode_passes_the_checker(sophie_layout):
    sheets, summary, _ = sophie_layout
    for s in summary["sheets"]:
        res = check_gcode((sheets / s["files"]["gcode"]).read_text(), bed=(600.0, 400.0))
        assert res.ok, res.messages()
        assert res.closed_contours == len(s["parts"])


def test_sophie_utilisation_floor(sophie_layout):
    _, summary, strips = sophie_layout
    area = sum(Polygon(s["outline2d"]).area for s in strips)
    assert summary["utilisation_full_sheets"] == pytest.approx(
        area / (summary["sheet_count"] * 600 * 400), rel=1e-3)
    # measured 0.389 on 3 sheets, the last one used to 321 mm, with the pocket nesting (0.364 on 3
    # full sheets with the stack nesting alone, 0.317 on 4 with the raster search alone); the
    # issue asks for 0.70, which these strongly curved strips do not allow (see the docstring)
    assert summary["nesting"] == "pockets"
    assert summary["utilisation"] >= 0.38
    assert summary["sheet_count"] <= 3
