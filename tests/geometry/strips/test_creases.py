"""Cut lines on sharp edges: a mechanical part's edges found, and the strips' coverage kept there.

The truth is the ring of rectangular section (a washer): a surface of revolution, whose conformal
coordinate along the section is the integral of arc length over the distance from the axis, so its
four edges lie at levels known in closed form, and a strip whose flat rungs folded over an edge
would lose the corner's area.
"""
from __future__ import annotations

import numpy as np
import pytest

from geometry.conformal import conformal_map
from geometry.strips import build_strips
from geometry.strips.creases import crease_levels, snap_levels
from geometry.strips.frame import st_coordinates, strip_frame
from rig.strips_stage import scaled_to_size
from tests.geometry.meshes import square_ring, torus

R, A, B = 3.0, 0.6, 0.08


@pytest.fixture(scope="module")
def ring():
    V, F, _ = square_ring(R, A, B)
    cmap, _ = scaled_to_size(conformal_map(V, F), 200.0)
    return cmap


def _analytic_gaps():
    """The section's four sides in the conformal coordinate (shares of its period): the bottom
    and top from R - a to R + a (ln((R + a) / (R - a))), the walls 2b / (R +- a)."""
    flat = np.log((R + A) / (R - A))
    sides = np.array([flat, 2 * B / (R + A), flat, 2 * B / (R - A)])
    return np.sort(sides / sides.sum())


def test_the_four_edges_of_a_washer_are_levels_of_the_family_across_its_section(ring):
    frame = strip_frame(ring)
    st = st_coordinates(ring, frame)
    found = {axis: crease_levels(ring.V, ring.F, st, frame, axis, 24) for axis in (0, 1)}
    across = [axis for axis in (0, 1) if len(found[axis])]
    assert len(across) == 1  # the edges run round the ring: leaves of one family only
    levels = found[across[0]]
    assert len(levels) == 4
    gaps = np.sort(np.diff(np.concatenate([levels, levels[:1] + 1.0])))
    np.testing.assert_allclose(gaps, _analytic_gaps(), atol=2e-3)


def test_a_smooth_torus_has_no_creases():
    V, F = torus(3.0, 1.0, n_vertices=3000, rng=np.random.default_rng(0))
    cmap = conformal_map(V, F)
    frame = strip_frame(cmap)
    st = st_coordinates(cmap, frame)
    assert all(len(crease_levels(cmap.V, cmap.F, st, frame, axis, 24)) == 0 for axis in (0, 1))


def test_snapping_moves_the_nearest_line_and_respaces_the_rest_in_proportion():
    edges, w = np.linspace(0.0, 1.0, 101), np.ones(100)  # even widths: proportion is distance
    levels = np.linspace(0.0, 1.0, 11)
    out, moved = snap_levels(levels, np.array([0.33]), 0.0, 1.0, False, (edges, w))
    assert moved == 1
    np.testing.assert_allclose(out[[0, 3, 10]], [0.0, 0.33, 1.0])  # the ends stay, 0.3 goes to 0.33
    np.testing.assert_allclose(np.diff(out[:4]), 0.11)  # the lines below share the new span evenly
    np.testing.assert_allclose(np.diff(out[3:]), 0.67 / 7)
    assert np.array_equal(levels, np.linspace(0.0, 1.0, 11))  # the input is not changed
    # A closed family: a crease just before the period's end takes the line at 0.
    out, moved = snap_levels(np.arange(10) / 10, np.array([0.98]), 0.0, 1.0, True, (edges, w))
    assert moved == 1 and np.all(np.diff(out) > 0)
    assert np.isclose(out, 0.98).any() and not np.isclose(out, 0.0).any()
    # Too far from any line (more than half a strip): left alone.
    out, moved = snap_levels(np.array([0.0, 0.5, 1.0]), np.array([0.74]), 0.0, 1.0, False, (edges, w))
    assert moved == 1 and np.isclose(out[1], 0.74)
    out, moved = snap_levels(np.array([0.0, 0.1, 1.0]), np.array([0.9]), 0.0, 1.0, False, (edges, w))
    assert moved == 0 and np.allclose(out, [0.0, 0.1, 1.0])


def test_a_washers_strips_cover_it_with_cut_lines_on_its_edges(ring):
    """Without the lines on the edges the strips fold over them: coverage 0.966 / 0.960 (measured)."""
    ss = build_strips(ring, 24, 24, min_width=3.0)
    report = ss.report
    fam = next(f for f in "hv" if f in report.get("creases", {}))
    assert report["creases"][fam]["lines_on_creases"] == 4
    for f in "hv":
        assert 0.98 <= report["coverage"][f] <= 1.03, report["coverage"]  # 0.990 / 1.000
    assert report["rung_widths_mm"][fam]["spread"] <= 3.0
    assert report["distance_to_mesh_mm"]["max_rel_diagonal"] <= 0.015
