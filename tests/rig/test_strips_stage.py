"""The strips stage writes what the issue and docs/CONTRACTS.md promise, in millimetres."""
from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from geometry.errors import InputError
from rig.strips_stage import write_strips
from tests.geometry.strip_maps import bent_rectangle_map, torus_map

REPORT_KEYS = {"h", "v", "length_mm", "width_mm", "flatten_error_max", "nonplanarity_max",
               "distance_to_mesh_mm", "coverage", "crossings"}


def test_torus_stage_writes_every_file(tmp_path):
    cmap = torus_map(nu=90, nv=30)
    rep = write_strips(cmap, tmp_path, strips=8, size=200.0)
    assert REPORT_KEYS <= set(rep)
    assert set(rep["width_mm"]) >= {"min", "mean", "max"}
    assert set(rep["distance_to_mesh_mm"]) >= {"mean", "max"}
    assert set(rep["coverage"]) == {"h", "v"}
    assert rep["scale"] == pytest.approx(200.0 / 8.0, rel=1e-3)  # torus R=3, r=1: longest side 8
    for name in ("strips.json", "strips.svg", "strips.png", "assembly.md"):
        assert (tmp_path / name).stat().st_size > 0
    assert not list(tmp_path.glob(".*tmp*"))  # nothing half-written left behind

    doc = json.loads((tmp_path / "strips.json").read_text())
    strips = doc["strips"]
    assert doc["units"] == "mm"
    assert {s["family"] for s in strips} == {"h", "v"}
    ids = {s["id"] for s in strips}
    for s in strips:
        assert {"id", "family", "label", "closed", "outline2d", "joins", "quads3d", "quads2d", "crossings"} <= set(s)
        q3, q2 = np.asarray(s["quads3d"]), np.asarray(s["quads2d"])
        assert q3.shape[1:] == (4, 3) and q2.shape == q3.shape[:2] + (2,)
        # Same quad, same corner order: the side lengths agree.
        for a, b in ((0, 1), (1, 2), (2, 3), (3, 0)):
            l3 = np.linalg.norm(q3[:, a] - q3[:, b], axis=1)
            l2 = np.linalg.norm(q2[:, a] - q2[:, b], axis=1)
            assert np.allclose(l2, l3, rtol=1e-3, atol=1e-3)
        out = np.asarray(s["outline2d"])
        assert not np.allclose(out[0], out[-1])
        poly = Polygon(out)
        assert poly.is_valid and poly.exterior.is_ccw
        assert s["closed"] and [j["label"] for j in s["joins"]] == [f"{s['id']}.J0"] * 2
        for c in s["crossings"]:
            assert c["with"] in ids and isinstance(c["over"], bool)
            assert poly.buffer(1e-6).contains(Point(c["at2d"]))
    # In millimetres: the torus is 200 mm across.
    allp = np.concatenate([np.asarray(s["quads3d"]).reshape(-1, 3) for s in strips])
    assert np.ptp(allp, axis=0).max() == pytest.approx(200.0, rel=0.02)

    svg = ET.parse(tmp_path / "strips.svg").getroot()
    assert svg.get("width").endswith("mm") and svg.get("height").endswith("mm")
    vb = [float(x) for x in svg.get("viewBox").split()]
    assert float(svg.get("width")[:-2]) == pytest.approx(vb[2], rel=1e-3)  # 1 user unit = 1 mm
    paths = [p for p in svg.iter("{http://www.w3.org/2000/svg}path") if p.get("id")]
    assert {p.get("id") for p in paths} == ids

    img = cv2.imread(str(tmp_path / "strips.png"))
    assert img is not None and img.shape[2] == 3
    # Both families' colours show: warm (h) and cool (v) pixels.
    b, g, r = (img[..., i].astype(int) for i in range(3))
    assert ((r - b) > 60).sum() > 1000 and ((b - r) > 60).sum() > 1000
    guide = (tmp_path / "assembly.md").read_text()
    assert "Weaving order" in guide and "h0" in guide and "v0" in guide


def test_stage_width_in_mm_after_scaling(tmp_path):
    cmap, _ = bent_rectangle_map(2.0, 1.0, nu=40, nv=20)
    rep = write_strips(cmap, tmp_path, width=10.0, size=200.0)
    # Bent onto half a cylinder of radius 2/pi, the longest side is the diameter 4/pi: the flat
    # 2 x 1 rectangle becomes (2 k) x (1 k) mm with k = 200 / (4 / pi).
    k = 200.0 / (4 / np.pi)
    assert rep["scale"] == pytest.approx(k, rel=2e-3)
    assert rep["h"] == round(1.0 * k / 10.0) and rep["v"] == round(2.0 * k / 10.0)
    assert rep["width_mm"]["mean"] == pytest.approx(10.0, rel=0.03)


def test_stage_rejects_bad_arguments(tmp_path):
    cmap, _ = bent_rectangle_map(2.0, 1.0, nu=20, nv=10)
    with pytest.raises(InputError):
        write_strips(cmap, tmp_path, strips=4, size=-1.0)
    with pytest.raises(InputError):
        write_strips(cmap, tmp_path, width=0.0)
    with pytest.raises(InputError):
        write_strips(cmap, tmp_path)
    assert not (tmp_path / "strips.json").exists()


def test_size_alone_gets_the_default_count(tmp_path):
    # `rig foliate MESH --size MM` without --strips or --width: strips at that size, 24 per family.
    from rig.strips_stage import DEFAULT_STRIPS, strip_options
    cmap = torus_map(nu=60, nv=24)
    rep = write_strips(cmap, tmp_path, size=120.0)
    assert (rep["h"], rep["v"]) == (DEFAULT_STRIPS, DEFAULT_STRIPS)
    assert "--size" in rep["default_count"]
    assert (tmp_path / "strips.json").exists()
    # Checked before any work: what the console can call before the conformal map.
    assert strip_options(size=50.0)["strips"] == DEFAULT_STRIPS
    assert strip_options(strips=8, size=50.0) == {"strips": 8, "strips_v": None, "width": None, "size": 50.0,
                                                  "default_count": False}
    for bad in ({}, {"strips_v": 4}, {"strips": 0}, {"size": -1.0}, {"width": float("nan")}):
        with pytest.raises(InputError):
            strip_options(**bad)


def test_strips_too_narrow_to_cut_are_named(tmp_path, caplog):
    # The 2 x 1 rectangle bent onto half a cylinder, at 200 mm: the flat rectangle is 2k x 1k mm
    # (k = 200 / (4 / pi)); 90 h strips are k / 90 = 1.75 mm wide, under the cuttable 2 mm, and
    # 20 v strips 15.7 mm.
    from rig.strips_stage import MIN_CUTTABLE_MM

    cmap, _ = bent_rectangle_map(2.0, 1.0, nu=40, nv=20)
    k = 200.0 / (4 / np.pi)
    assert k / 90 < MIN_CUTTABLE_MM < k / 20
    with caplog.at_level("WARNING", logger="rig.strips_stage"):
        rep = write_strips(cmap, tmp_path, strips=90, strips_v=20, size=200.0)
    named = {s["id"]: s["min_width_mm"] for s in rep["narrow_strips"]}
    doc = json.loads((tmp_path / "strips.json").read_text())
    assert set(named) == {s["id"] for s in doc["strips"] if s["family"] == "h"}
    assert np.allclose(list(named.values()), k / 90, rtol=0.03)
    assert len(rep["warnings"]) == 1 and "90 of 110 strips are narrower than 2 mm" in rep["warnings"][0]
    assert "narrower than 2 mm" in caplog.text

    wide = write_strips(cmap, tmp_path / "wide", strips=10, strips_v=20, size=200.0)
    assert "narrow_strips" not in wide and "warnings" not in wide


def test_a_tip_is_not_a_waist():
    # Flattened strips along x, rungs across y: one tapers to a 0.5 mm tip at its open end (a strip
    # meeting a boundary at a slant, or a fork; the last 3 rungs at each end are its tip), one
    # narrows to 1 mm in the middle; the same narrowing on a closed loop counts at the seam too.
    from types import SimpleNamespace

    from rig.strips_stage import narrow_strips

    def strip(sid, widths, closed=False):
        x = np.arange(len(widths), dtype=float) * 10.0
        w = np.asarray(widths, dtype=float)
        quads = [[[x[i], 0], [x[i + 1], 0], [x[i + 1], w[i + 1]], [x[i], w[i]]] for i in range(len(w) - 1)]
        return SimpleNamespace(id=sid, closed=closed, quads2d=np.asarray(quads))

    tip = strip("h0", [10, 8, 6, 0.5])
    waist = strip("h1", [10, 10, 10, 1, 10, 10, 10])
    loop = strip("v0", [1.5, 10, 10, 10], closed=True)
    found = narrow_strips(SimpleNamespace(strips=[tip, waist, loop]))
    assert [sid for sid, _ in found] == ["h1", "v0"]
    assert [w for _, w in found] == pytest.approx([1.0, 1.5])


class _Built(Exception):
    """Raised by a stand-in build_strips once it has what it was called with."""


@pytest.mark.parametrize("given, handed", [
    ({}, 3.0),                       # the default: geometry.strips.widths.SPREAD_TARGET
    ({"even_widths": 2.5}, 2.5),
    ({"even_widths": 0}, None),      # 0 turns the evening off
    ({"even_widths": None}, None),
])
def test_even_widths_reach_build_strips(tmp_path, monkeypatch, given, handed):
    import rig.strips_stage
    seen = {}

    def build_strips(cmap, strips, strips_v, **kw):
        seen.update(kw)
        raise _Built

    monkeypatch.setattr(rig.strips_stage, "build_strips", build_strips)
    cmap, _ = bent_rectangle_map(2.0, 1.0, nu=20, nv=10)
    with pytest.raises(_Built):
        write_strips(cmap, tmp_path, strips=4, min_width=3.0, **given)
    assert seen["even_widths"] == handed and seen["min_width"] == 3.0


@pytest.mark.parametrize("bad", [-1.0, 0.5, 0.999, float("nan"), float("inf"), "abc", True])
def test_a_bad_even_widths_ratio_is_refused_by_name(bad):
    from rig.strips_stage import strip_options
    with pytest.raises(InputError, match="--even-widths must be a ratio of at least 1") as exc:
        strip_options(strips=8, even_widths=bad)
    assert "--even-widths 3" in exc.value.hint     # what to do instead


@pytest.mark.parametrize("good", [0, 0.0, 1, 1.0, 3.0, 12])
def test_even_widths_ratios_that_are_taken(good):
    from rig.strips_stage import strip_options
    assert strip_options(strips=8, even_widths=good)["strips"] == 8


@pytest.mark.slow
def test_the_ring_sample_at_the_station_defaults_ends_in_sheets(tmp_path, capsys):
    """Issue 23's first press of Start: the ring sample, scanned by the simulated rig, with no strip
    option (12 + 12 strips, 150 mm, 3 mm minimum width). It faulted at layout: three outlines crossed
    themselves (h20-2b, v16a, v19b) and 8 strips were under 3 mm. The file as written is judged by
    the tests' own checks."""
    from rig.cli import main
    from rig.commands.demo import sample_mesh
    from tests.geometry.strip_file_checks import check_sheets, check_strips_file

    def report_of(job):
        return json.loads((job / "foliate" / "report.json").read_text())["strips"]

    obj = sample_mesh("ring", tmp_path)
    jobs = tmp_path / "jobs"
    assert main(["run", "--object", str(obj), "--sim", "--jobs", str(jobs), "--name", "ring", "--no-cut",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["state"] == "ready_to_cut"
    job = jobs / "ring"
    figures = check_strips_file(job / "foliate" / "strips.json", min_width=3.0)
    assert figures["bad_outlines"] == [] and figures["rungs_under_min"] == 0, figures["under_min"][:3]
    assert figures["problems"] == [], figures["problems"][:5]
    assert check_sheets(job / "sheets")["problems"] == []
    assert sorted(job.glob("sheets/sheet_*.gcode"))
    report = report_of(job)
    assert report["asked"] == {"h": 12, "v": 12}
    assert report["contract"]["broken"] == 0
    # What was repaired is said (since the mesh stage closes and fairs the ring's unseen parts, the
    # scanned ring needs no repair at these defaults, so the list may be empty).
    assert all(r["strip"] and r["how"] for r in report["repairs"])
    assert "narrow_strips" not in report
