"""Pocket nesting: the skyline stack plus pockets filled; every placement exact.

Truths: shapely distances and areas of the placed polygons recomputed here, and a part that can
only go into the closed cavity of another (its mouth narrower than the part), where no drop onto a
skyline can put it: if it is there, the pocket search found it.
"""
from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from fabricate.pocket_nesting import nest_pockets, placing_orders
from fabricate.stacking import nest_stacked
from geometry.errors import InputError
from tests.fabricate.nest_checks import assert_nesting_valid, placed_polygons
from tests.fabricate.strip_fixtures import woven_set


def _c_shape(outer=80.0, wall=10.0, mouth=4.0):
    """A square ring with a slot of width ``mouth`` in its right wall (a closed pocket)."""
    ring = box(0, 0, outer, outer).difference(box(wall, wall, outer - wall, outer - wall))
    slot = box(outer - wall - 1, outer / 2 - mouth / 2, outer + 1, outer / 2 + mouth / 2)
    return np.asarray(ring.difference(slot).exterior.coords)[:-1]


def test_a_part_goes_into_the_cavity_of_another():
    c = _c_shape()
    small = np.array([[0, 0], [40, 0], [40, 20], [0, 20]], float)
    outlines = [c, small]
    # 110 x 100 sheet, 5 mm margin: beside the C (17 mm) or above it (7 mm) there is no room
    nest = nest_pockets(outlines, sheet=(110.0, 100.0), margin=5.0, spacing=3.0)
    assert_nesting_valid(outlines, nest, rotations_only=True)
    assert nest.sheet_count == 1
    (_, cp), (_, sp) = placed_polygons(outlines, nest)
    assert sp.within(cp.convex_hull)
    # the skyline alone cannot reach the cavity through a 4 mm mouth: it needs a second sheet
    assert nest_stacked(outlines, sheet=(110.0, 100.0), margin=5.0, spacing=3.0).sheet_count == 2


def test_woven_mix_is_placed_exactly():
    strips = woven_set(16, rng=np.random.default_rng(4), max_len=560)
    outlines = [s["outline2d"] for s in strips]
    nest = nest_pockets(outlines, sheet=(600.0, 400.0), margin=5.0, spacing=3.0)
    assert_nesting_valid(outlines, nest, rotations_only=True)
    assert sum(nest.part_area) == pytest.approx(sum(Polygon(o).area for o in outlines), rel=1e-9)
    # the used band of every sheet reaches its highest part (plus the margin), no further
    for k in range(nest.sheet_count):
        top = max(poly.bounds[3] for s, poly in placed_polygons(outlines, nest) if s == k)
        assert nest.used_height[k] == pytest.approx(min(400.0, top + 5.0))


def test_shortening_the_last_sheet_never_uses_more_material():
    strips = woven_set(14, rng=np.random.default_rng(8), max_len=500)
    outlines = [s["outline2d"] for s in strips]
    plain = nest_pockets(outlines, sheet=(600.0, 400.0), spacing=2.0, shorten_last=False)
    short = nest_pockets(outlines, sheet=(600.0, 400.0), spacing=2.0)
    assert_nesting_valid(outlines, short, rotations_only=True)
    assert (short.sheet_count, short.used_height[-1]) <= (plain.sheet_count,
                                                          plain.used_height[-1] + 1e-9)


def test_seeded_orders_repeat_and_rotation_steps_hold():
    strips = woven_set(8, rng=np.random.default_rng(2), max_len=400)
    outlines = [s["outline2d"] for s in strips]
    polys = [Polygon(o) for o in outlines]
    a = placing_orders(polys, rng=np.random.default_rng(7), shuffles=3)
    b = placing_orders(polys, rng=np.random.default_rng(7), shuffles=3)
    assert a == b and all(sorted(o) == list(range(8)) for o in a)
    n1 = nest_pockets(outlines, rng=np.random.default_rng(7), shuffles=2, rotation_step_deg=90.0)
    n2 = nest_pockets(outlines, rng=np.random.default_rng(7), shuffles=2, rotation_step_deg=90.0)
    assert n1.placements == n2.placements
    assert_nesting_valid(outlines, n1, rotations_only=True)
    assert all(abs(p.angle_deg / 90.0 - round(p.angle_deg / 90.0)) < 1e-9 for p in n1.placements)


def test_bad_input_is_refused():
    big = [[0, 0], [700, 0], [700, 50], [0, 50]]
    with pytest.raises(InputError):
        nest_pockets([big], sheet=(600.0, 400.0))
    square = [[0, 0], [10, 0], [10, 10], [0, 10]]
    with pytest.raises(ValueError):
        nest_pockets([square, square], orders=[[0, 0]])
