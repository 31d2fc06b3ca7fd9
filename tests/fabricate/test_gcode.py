"""Laser G-code: kerf compensation, cut order, travel, the header's estimate, materials.

Truths: geometry known in advance (a rectangle's kerf-offset size, nested squares' order), travel
optima on a line, the strict checker (tested in test_gcode_check.py) and the materials file format.
"""
from __future__ import annotations

import re

import numpy as np
import pytest
from shapely.geometry import LineString, Polygon

from fabricate.artwork import StripArt, strip_artwork, transform_art
from fabricate.gcode import _Item, estimate_gcode_seconds, order_items, sheet_gcode, travel_length
from fabricate.gcode_check import check_gcode
from fabricate.materials import get_material, load_materials
from fabricate.nesting import nest_outlines
from fabricate.planner import Machine
from geometry.errors import InputError
from tests.fabricate.strip_fixtures import arc_strip, wavy_strip

BED = (400.0, 300.0)
MACHINE = Machine(bed=BED)


def _rect(x0, y0, w, h, key="r"):
    return StripArt(key=key, label=key,
                    outline=np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]], float))


def _runs(text):
    """Laser-on polylines of a program, each with the S word in effect and the section name."""
    runs, cur, pos, laser, power, op = [], None, np.zeros(2), False, 0, ""
    for line in text.splitlines():
        m = re.match(r";\s*op:\s*(\w+)", line)
        if m:
            op = m.group(1)
        code = line.split(";")[0].strip()
        if not code:
            continue
        if code.startswith("M4"):
            laser, power = True, int(code.split("S")[1])
            cur = None
        elif code == "M5":
            laser = False
            if cur:
                runs.append(cur)
            cur = None
        elif code.startswith(("G0", "G1")):
            x = re.search(r"X([-\d.]+)", code)
            y = re.search(r"Y([-\d.]+)", code)
            new = pos.copy()
            if x:
                new[0] = float(x.group(1))
            if y:
                new[1] = float(y.group(1))
            if code.startswith("G1") and laser:
                if cur is None:
                    cur = {"op": op, "S": power, "pts": [pos.copy()]}
                cur["pts"].append(new.copy())
            pos = new
    return runs


@pytest.fixture(scope="module")
def sheet_program():
    strips = [arc_strip(400.0, 15.0, 35.0, sid="h0", pitch=15.0),
              wavy_strip(300.0, 18.0, 5.0, 300.0, sid="v0", pitch=18.0, partner="h"),
              wavy_strip(200.0, 12.0, 3.0, 200.0, sid="v1", pitch=12.0, partner="h")]
    arts = [strip_artwork(s) for s in strips]
    nest = nest_outlines([a.outline for a in arts], sheet=BED)
    assert nest.sheet_count == 1
    placed = [transform_art(arts[p.index], p.matrix()) for p in nest.placements]
    mat = get_material("card")
    text, summary = sheet_gcode(placed, mat, machine=MACHINE, job_name="unit test")
    return text, summary, placed, mat


def test_generated_program_passes_the_strict_checker(sheet_program):
    text, summary, placed, mat = sheet_program
    res = check_gcode(text, bed=BED)
    assert res.ok, res.messages()
    assert res.closed_contours == len(placed)
    lines = text.splitlines()
    assert max(len(l) for l in lines) <= 80
    assert lines[-1] == "M5"
    assert "; job: unit test" in lines and any(l.startswith("; material: card") for l in lines)
    # laser off on every rapid, checked here independently of the checker
    laser = False
    for l in lines:
        if l.startswith("M4"):
            laser = True
        elif l == "M5":
            laser = False
        elif l.startswith("G0"):
            assert not laser
    x0, y0, x1, y1 = res.bounds
    assert 0 <= x0 and 0 <= y0 and x1 <= BED[0] and y1 <= BED[1]


def test_header_estimate_is_the_planner_time_of_the_program(sheet_program):
    text, summary, _, _ = sheet_program
    m = re.search(r"^; estimated_s: ([\d.]+)$", text, re.M)
    assert m and float(m.group(1)) == summary["estimated_s"]
    again = estimate_gcode_seconds(text, MACHINE)
    assert again == pytest.approx(float(m.group(1)), abs=0.06)
    # a lower bound anyone can compute: the laser-on length at the programmed feeds
    runs = _runs(text)
    feeds = {"engrave": 3000.0, "score": 3000.0, "cut": 1200.0}
    burn = sum(np.sum(np.hypot(*np.diff(np.array(r["pts"]), axis=0).T)) / feeds[r["op"]] * 60
               for r in runs)
    assert float(m.group(1)) > burn


def test_operations_order_power_and_marks_before_cuts(sheet_program):
    text, _, placed, mat = sheet_program
    runs = _runs(text)
    ops = [r["op"] for r in runs]
    first_cut = ops.index("cut")
    assert set(ops[:first_cut]) <= {"engrave", "score"} and set(ops[first_cut:]) == {"cut"}
    assert ops.index("score") > max(i for i, o in enumerate(ops) if o == "engrave")
    for r in runs:
        assert r["S"] == mat.operation(r["op"]).power
    # every mark and label lies inside some strip's outline
    polys = [Polygon(a.outline).buffer(1e-3) for a in placed]
    for r in runs[:first_cut]:
        P = np.array(r["pts"])
        assert any(p.contains(LineString(P)) for p in polys)


def test_kerf_offsets_outlines_outward_by_half_the_kerf():
    mat = get_material("leather")          # kerf 0.2, two cut passes
    text, _ = sheet_gcode([_rect(50, 60, 100, 20)], mat, machine=MACHINE)
    cuts = [r for r in _runs(text) if r["op"] == "cut"]
    assert len(cuts) == mat.cut.passes == 2
    P = np.array(cuts[0]["pts"])
    assert np.allclose(P[0], P[-1])
    poly = Polygon(P[:-1])
    assert poly.bounds == pytest.approx((49.9, 59.9, 150.1, 80.1), abs=1e-9)
    assert poly.area == pytest.approx(100.2 * 20.2, rel=1e-9)


def test_inner_contours_are_cut_before_the_contours_around_them():
    mat = get_material("card")
    arts = [_rect(10, 10, 200, 200, "outer"), _rect(50, 50, 20, 20, "inner"),
            _rect(300, 10, 50, 50, "other"), _rect(55, 55, 10, 10, "innermost")]
    text, _ = sheet_gcode(arts, mat, machine=MACHINE)
    assert check_gcode(text, bed=BED).ok
    cuts = [Polygon(np.array(r["pts"])[:-1]) for r in _runs(text) if r["op"] == "cut"]
    areas = [round(c.area) for c in cuts]
    assert areas.index(round(10.15 ** 2)) < areas.index(round(20.15 ** 2)) < areas.index(round(200.15 ** 2))


def test_travel_order_finds_the_optimum_on_a_line():
    rng = np.random.default_rng(5)
    xs = rng.permutation(np.arange(10.0, 210.0, 10.0))
    items = [_Item([np.array([[x, 0.0], [x + 2.0, 0.0]])]) for x in xs]
    tour, _ = order_items(items, np.zeros(2))
    # from the origin along the line: only the 8 mm gaps between segments are travelled
    assert travel_length(tour, np.zeros(2)) == pytest.approx(10.0 + 19 * 8.0, abs=1e-9)
    assert travel_length(tour, np.zeros(2)) < travel_length(items, np.zeros(2))


def test_two_opt_untangles_a_crossing_tour():
    # points on a circle given in a scrambled order: the best open tour walks around the circle
    rng = np.random.default_rng(2)
    ang = rng.permutation(np.linspace(0, 2 * np.pi, 40, endpoint=False))
    items = [_Item([np.array([[200 + 100 * np.cos(a), 150 + 100 * np.sin(a)]] * 2) + [[0, 0], [0.01, 0]]])
             for a in ang]
    tour, _ = order_items(items, np.array([300.0, 150.0]))
    length = travel_length(tour, np.array([300.0, 150.0]))
    chord = 2 * 100 * np.sin(np.pi / 40)
    assert length <= 39 * chord * 1.05


def test_travel_order_does_not_depend_on_the_clock(monkeypatch):
    """A loaded machine writes the same G-code: the 2-opt stops after its sweeps, not after a time."""
    import time as _time

    import fabricate.gcode as gcode

    rng = np.random.default_rng(11)
    items = [_Item([np.array([p, p + [0.5, 0.0]])]) for p in rng.uniform(0, 300, size=(60, 2))]
    start = np.zeros(2)
    calm, _ = order_items(items, start)
    monkeypatch.setattr(gcode, "_TWO_OPT_SWEEPS", 0)
    greedy, _ = order_items(items, start)
    assert travel_length(calm, start) < travel_length(greedy, start) - 1.0  # the 2-opt did work here
    monkeypatch.undo()
    clock = iter(np.arange(0.0, 1e6, 10.0))  # every look at the clock: ten more seconds gone
    monkeypatch.setattr(gcode, "time", type("SlowClock", (), {"perf_counter": staticmethod(lambda: next(clock)),
                                                                "time": _time.time}))
    busy, _ = order_items(items, start)
    assert [it.entry().tolist() for it in busy] == [it.entry().tolist() for it in calm]


def test_material_presets_and_user_file(tmp_path):
    mats = load_materials()
    assert {"paper", "card", "leather", "plywood"} <= set(mats)
    for m in mats.values():
        for op in ("engrave", "score", "cut"):
            o = m.operation(op)
            assert 0 <= o.power <= 1000 and o.speed > 0 and o.passes >= 1
        assert m.kerf_mm > 0
    f = tmp_path / "mine.toml"
    f.write_text('[felt]\ndescription = "wool felt 2 mm"\n'
                 'cut = { power = 900, speed = 400, passes = 3, kerf_mm = 0.3 }\n'
                 'score = { power = 300, speed = 2000 }\nengrave = { power = 250, speed = 2500 }\n')
    felt = get_material("felt", f)
    assert felt.cut.passes == 3 and felt.kerf_mm == 0.3 and felt.score.passes == 1
    assert "card" in load_materials(f)
    with pytest.raises(InputError, match="unknown material"):
        get_material("granite")
    f.write_text("[bad]\ncut = { power = 2000, speed = 400 }\nscore = { power = 1, speed = 1 }\n"
                 "engrave = { power = 1, speed = 1 }\n")
    with pytest.raises(InputError, match="power"):
        load_materials(f)
    f.write_text("[bad\n")
    with pytest.raises(InputError, match="TOML"):
        load_materials(f)
