"""Stack nesting: exact placements; identical curved strips stacked as tightly as geometry allows.

Truth: translated copies of one arc of width w at vertical pitch d are at least ``d cos(theta)``
apart, theta the largest slope angle of the arc's centre line, so a stack at the spacing s needs a
pitch of no more than ``(w + s) / cos(theta)``.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Polygon

from fabricate.nesting import check_nesting
from fabricate.stacking import nest_stacked
from geometry.errors import InputError
from tests.fabricate.strip_fixtures import arc_strip, woven_set


def test_identical_arcs_stack_at_the_analytic_pitch():
    sweep, radius, width, spacing = 40.0, 600.0, 15.0, 3.0
    strips = [arc_strip(radius, width, sweep, sid=f"h{i}", start_deg=70.0) for i in range(12)]
    outlines = [s["outline2d"] for s in strips]
    nest = nest_stacked(outlines, sheet=(600.0, 400.0), margin=5.0, spacing=spacing)
    assert check_nesting(outlines, nest) == []
    assert nest.sheet_count == 1
    theta = math.radians(sweep / 2)
    one = Polygon(outlines[0])
    # the arc's own height when laid with its chord along x, plus 11 pitches
    chord_height = radius + width / 2 - (radius - width / 2) * math.cos(theta)
    bound = 5.0 + chord_height + 11 * (width + spacing) / math.cos(theta) + 5.0
    assert nest.used_height[0] <= bound + 1.0
    # and not impossibly tight: the strips' own area plus the spacing bands must fit below
    assert nest.used_height[0] * 590 >= 12 * one.area


def test_woven_mix_is_stacked_exactly_inside_the_margin():
    strips = woven_set(20, rng=np.random.default_rng(3), max_len=560)
    outlines = [s["outline2d"] for s in strips]
    for order in ("given", "area"):
        nest = nest_stacked(outlines, sheet=(600.0, 400.0), margin=5.0, spacing=3.0, order=order)
        assert check_nesting(outlines, nest) == []
        area = sum(Polygon(o).area for o in outlines)
        assert sum(nest.part_area) == pytest.approx(area, rel=1e-9)


def test_rotation_steps_are_respected_when_stacking():
    strips = [arc_strip(300.0, 15.0, 40.0, sid=f"h{i}") for i in range(6)]
    outlines = [s["outline2d"] for s in strips]
    nest = nest_stacked(outlines, sheet=(400.0, 300.0), rotation_step_deg=90.0)
    assert check_nesting(outlines, nest) == []
    assert all(abs(p.angle_deg / 90.0 - round(p.angle_deg / 90.0)) < 1e-9 for p in nest.placements)


def test_a_part_larger_than_the_sheet_is_an_input_error():
    big = [[0, 0], [700, 0], [700, 50], [0, 50]]
    with pytest.raises(InputError):
        nest_stacked([big], sheet=(600.0, 400.0))
