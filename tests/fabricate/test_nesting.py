"""Nesting: every strip placed once, inside the margin, never closer than the spacing.

The truths come from geometry the nesting code does not compute: shapely distances and areas of
the placed polygons recomputed here, analytic strip areas, and a rectangle packing whose optimum
is known.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from fabricate.nesting import fits_sheet, nest_outlines, split_strips
from geometry.errors import InputError
from tests.fabricate.nest_checks import assert_nesting_valid, placed_polygons
from tests.fabricate.strip_fixtures import arc_strip, wavy_strip, woven_set


def test_woven_strips_are_nested_without_overlap_inside_the_margin():
    rng = np.random.default_rng(7)
    strips = woven_set(24, rng=rng, max_len=560)
    outlines = [s["outline2d"] for s in strips]
    nesting = nest_outlines(outlines, sheet=(600.0, 400.0), margin=5.0, spacing=3.0)
    assert_nesting_valid(outlines, nesting)
    area = sum(Polygon(o).area for o in outlines)
    util = nesting.utilisation()
    assert sum(nesting.part_area) == pytest.approx(area, rel=1e-9)
    assert util["full_sheets"] == pytest.approx(area / (nesting.sheet_count * 600 * 400), rel=1e-9)
    # no more sheets than twice the area lower bound (random curved mix is hard to pack)
    assert nesting.sheet_count <= 2 * math.ceil(area / (590 * 390))


def test_known_optimum_rectangles_fill_one_sheet_exactly():
    # 6 x 3 rectangles of 98 x 18 with 2 mm gaps need 598 x 58 inside the margin: one sheet.
    rect = [[0, 0], [98, 0], [98, 18], [0, 18]]
    outlines = [rect] * 18
    nesting = nest_outlines(outlines, sheet=(612.0, 72.0), margin=5.0, spacing=2.0)
    assert_nesting_valid(outlines, nesting)
    assert nesting.sheet_count == 1
    # one more rectangle cannot fit on that sheet
    nesting = nest_outlines(outlines + [rect], sheet=(612.0, 72.0), margin=5.0, spacing=2.0)
    assert nesting.sheet_count == 2
    assert_nesting_valid(outlines + [rect], nesting)


def test_rotation_steps_are_respected():
    strips = [arc_strip(300.0, 15.0, 40.0, sid=f"h{i}") for i in range(6)]
    outlines = [s["outline2d"] for s in strips]
    nesting = nest_outlines(outlines, sheet=(400.0, 300.0), rotation_step_deg=90.0)
    assert_nesting_valid(outlines, nesting)
    for p in nesting.placements:
        assert p.angle_deg % 90.0 == pytest.approx(0.0, abs=1e-9)


def test_part_larger_than_the_sheet_is_a_clear_error():
    big = [[0, 0], [700, 0], [700, 500], [0, 500]]
    with pytest.raises(InputError, match="does not fit"):
        nest_outlines([big], sheet=(600.0, 400.0))
    assert not fits_sheet(big, sheet=(600.0, 400.0))
    # a diagonal fit: 620 x 10 fits a 600 x 400 sheet only turned
    thin = [[0, 0], [620, 0], [620, 10], [0, 10]]
    assert fits_sheet(thin, sheet=(600.0, 400.0), margin=5.0)
    assert not fits_sheet(thin, sheet=(600.0, 400.0), margin=5.0, diagonal=False)
    # split_strips cuts such a strip rather than give it a sheet of its own
    long_thin = wavy_strip(650.0, 10.0, 1.0, 600.0, sid="h5", pitch=20.0)
    assert len(split_strips([long_thin], sheet=(600.0, 400.0), margin=5.0)) == 2
    nesting = nest_outlines([thin], sheet=(600.0, 400.0), margin=5.0, spacing=3.0)
    assert_nesting_valid([thin], nesting)


def test_long_strip_is_split_at_a_crossing_with_matching_join_labels():
    strip = wavy_strip(1000.0, 20.0, 8.0, 400.0, sid="h1", pitch=25.0)
    pieces = split_strips([strip], sheet=(600.0, 400.0), margin=5.0)
    assert len(pieces) == 2
    assert {p["piece_of"] for p in pieces} == {"h1"}
    assert len({p["label"] for p in pieces}) == 2
    total = sum(Polygon(p["outline2d"]).area for p in pieces)
    assert total == pytest.approx(Polygon(strip["outline2d"]).area, rel=1e-6)
    for p in pieces:
        assert fits_sheet(p["outline2d"], sheet=(600.0, 400.0), margin=5.0, diagonal=False)
        assert Polygon(p["outline2d"]).exterior.is_ccw
    joins = [[j for j in p["joins"] if isinstance(j, dict)] for p in pieces]
    assert len(joins[0]) == len(joins[1]) == 1
    assert joins[0][0]["label"] == joins[1][0]["label"]
    # the cut goes through a crossing of the strip
    at = np.array(joins[0][0]["at2d"])
    dist = min(np.hypot(*(at - c["at2d"])) for c in strip["crossings"])
    assert dist < 0.01 * 20.0
    # every crossing is on the piece that holds it (the one at the cut on both)
    for c in strip["crossings"]:
        holders = [p for p in pieces if any(d["with"] == c["with"] for d in p["crossings"])]
        assert 1 <= len(holders) <= 2
        for p in holders:
            assert Polygon(p["outline2d"]).buffer(1e-6).contains(Point(c["at2d"]))


def test_very_long_strip_is_split_into_as_many_pieces_as_needed():
    strip = wavy_strip(1900.0, 15.0, 5.0, 500.0, sid="v2", pitch=30.0)
    pieces = split_strips([strip], sheet=(600.0, 400.0), margin=5.0)
    # 590 mm along the sheet inside the margin: 4 pieces at least, and a greedy cut at crossings
    # every 30 mm must not need more
    assert len(pieces) == math.ceil(1900.0 / 590.0)
    for p in pieces:
        assert fits_sheet(p["outline2d"], sheet=(600.0, 400.0), margin=5.0, diagonal=False)
    labels = [j["label"] for p in pieces for j in p["joins"] if isinstance(j, dict)]
    # every join label appears on exactly two pieces
    assert all(labels.count(lab) == 2 for lab in labels)
    assert len(set(labels)) == len(pieces) - 1


def test_too_long_strip_without_crossings_is_a_clear_error():
    strip = wavy_strip(900.0, 15.0, 5.0, 500.0, sid="h9", pitch=25.0)
    strip["crossings"] = []
    with pytest.raises(InputError, match="h9"):
        split_strips([strip], sheet=(600.0, 400.0), margin=5.0)


def test_split_keeps_existing_seam_labels_apart_and_on_their_piece():
    strip = wavy_strip(1000.0, 20.0, 8.0, 400.0, sid="h1", pitch=25.0, closed=True)
    strip["joins"] = [{"label": "h1.J1", "end": "start", "at2d": [0.0, 0.0],
                       "across": [[0.0, -10.0], [0.0, 10.0]]},
                      {"label": "h1.J1", "end": "end", "at2d": strip["quads2d"][-1][1],
                       "across": [strip["quads2d"][-1][1], strip["quads2d"][-1][2]]}]
    pieces = split_strips([strip], sheet=(600.0, 400.0), margin=5.0)
    assert len(pieces) == 2
    for p in pieces:
        labels = [j["label"] for j in p["joins"]]
        # the seam stays on the piece holding that end; the new cut gets a fresh label
        assert labels.count("h1.J1") == 1 and "h1.J2" in labels
        for j in p["joins"]:
            assert Polygon(p["outline2d"]).distance(Point(j["at2d"])) < 0.5


def test_surface_neighbours_recover_the_relative_rotation():
    from fabricate.nesting import surface_neighbours

    # two strips side by side on a plane (z = 0); the second is stored turned by 30 degrees
    a = wavy_strip(200.0, 10.0, 0.0, 400.0, sid="h0")
    b = wavy_strip(200.0, 10.0, 0.0, 400.0, sid="h1")
    shift = np.array([0.0, 10.0])
    b["quads3d"] = [[[x, y + 10.0, 0.0] for x, y in q] for q in b["quads2d"]]
    ang = np.radians(30.0)
    R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    b["quads2d"] = [[list(R @ (np.array(p) + shift)) for p in q] for q in b["quads2d"]]
    c = wavy_strip(200.0, 10.0, 0.0, 400.0, sid="v0", family="v")   # other family: ignored
    nb = surface_neighbours([a, b, c])
    assert set(nb) == {0, 1}
    (j, rel), = nb[1]
    assert j == 0 and rel == pytest.approx(-30.0, abs=1e-6)
    (j, rel), = nb[0]
    assert j == 1 and rel == pytest.approx(30.0, abs=1e-6)
    # and used as a hint the second strip is tried turned back into line with the first
    outlines = [a["outline2d"], (np.asarray(b["outline2d"]) + shift) @ R.T]
    nest = nest_outlines(outlines, sheet=(300.0, 100.0), margin=5.0, spacing=2.0, neighbours=nb)
    assert_nesting_valid(outlines, nest)
    assert nest.sheet_count == 1


def test_nest_best_keeps_the_better_order():
    from fabricate.nesting import nest_best

    rng = np.random.default_rng(3)
    strips = woven_set(10, rng=rng, max_len=400)
    outlines = [s["outline2d"] for s in strips]
    runs = [nest_outlines(outlines, order=o) for o in ("given", "area")]
    seen = []
    best = nest_best(outlines, progress=lambda f, m: seen.append(f))
    assert_nesting_valid(outlines, best)
    key = min((n.sheet_count, -round(n.utilisation()["overall"], 6)) for n in runs)
    assert (best.sheet_count, -round(best.utilisation()["overall"], 6)) == key
    assert seen == sorted(seen) and seen[-1] == pytest.approx(1.0)
