"""Cut lines on sharp edges: a mechanical part's edges found, and the strips' coverage kept there.

The truth is the ring of rectangular section (a washer): a surface of revolution, whose conformal
coordinate along the section is the integral of arc length over the distance from the axis, so its
four edges lie at levels known in closed form, and a strip whose flat rungs folded over an edge
would lose the corner's area. A frame swept round a rounded square is not of revolution: its
edges run along the leaves but drift across their levels, and are made levels first.
"""
from __future__ import annotations

import numpy as np
import pytest

from geometry.conformal import conformal_map
from geometry.strips import build_strips
from geometry.strips.creases import DRIFT_MAX_ANGLE_DEG, crease_levels, snap_levels, straighten_creases
from geometry.strips.frame import st_coordinates, strip_frame
from rig.strips_stage import scaled_to_size
from tests.geometry.meshes import holed_block, square_ring, swept_frame, torus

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


@pytest.fixture(scope="module")
def frame_part():
    V, F = swept_frame()
    cmap, _ = scaled_to_size(conformal_map(V, F), 200.0)
    return cmap


def _edge_levels(cmap, st, axis, nv=60, rows=(0, 20, 30, 50)):
    """The family's coordinate along the frame's four edges: the mesh edges joining two nodes of
    one corner row of :func:`swept_frame`'s grid (node ``i * nv + j``, row ``j``)."""
    F = cmap.F
    a, b = F.ravel(), F[:, [1, 2, 0]].ravel()
    on = np.isin(a % nv, rows) & (a % nv == b % nv)
    face, corner = np.repeat(np.arange(len(F)), 3)[on], np.tile(np.arange(3), len(F))[on]
    return 0.5 * (st[face, corner, axis] + st[face, (corner + 1) % 3, axis])


def test_a_swept_frames_edges_drift_across_the_levels_until_straightened(frame_part):
    frame = strip_frame(frame_part)
    st = st_coordinates(frame_part, frame)
    axis = next(a for a in (0, 1) if straighten_creases(frame_part.V, frame_part.F, st, frame, a, 24)[1])
    assert len(crease_levels(frame_part.V, frame_part.F, st, frame, axis, 24)) == 0  # no level follows them
    moved, info = straighten_creases(frame_part.V, frame_part.F, st, frame, axis, 24)
    assert info["edges"] == 4 and info["max_tilt_deg"] <= DRIFT_MAX_ANGLE_DEG
    assert info["drift_strips"] > 0.3  # they drift by most of a strip
    levels = crease_levels(frame_part.V, frame_part.F, moved, frame, axis, 24)
    assert len(levels) == 4
    # The edges now lie on the four levels, to a twentieth of a strip; before, they spread.
    for coords, most in ((moved, 0.05 / 24), (st, None)):
        x = np.mod(_edge_levels(frame_part, coords, axis), 1.0)
        d = np.abs(x[:, None] - levels[None])
        off = np.minimum(d, 1 - d).min(axis=1)
        if most:
            assert np.percentile(off, 99) < most
        else:
            assert np.percentile(off, 90) > 0.2 / 24
    # The other coordinate is untouched, and the input too.
    np.testing.assert_array_equal(moved[:, :, 1 - axis], st[:, :, 1 - axis])
    np.testing.assert_array_equal(st, st_coordinates(frame_part, frame))


def test_a_swept_frames_strips_cover_it_once_its_edges_are_followed(frame_part):
    ss = build_strips(frame_part, 24, 24, min_width=3.0)
    rep = ss.report
    assert rep["creases"]["straightened_kept"]
    for f in "hv":
        assert 0.98 <= rep["coverage"][f] <= 1.03, rep["coverage"]  # 0.990 / 0.996
        assert rep["rung_widths_mm"][f]["spread"] <= 3.0
    assert rep["distance_to_mesh_mm"]["max_rel_diagonal"] <= 0.015
    assert rep["marks_apart_mm"]["max"] <= 1.0
    plain = build_strips(frame_part, 24, 24, min_width=3.0, follow_edges=False).report
    assert "creases" not in plain
    assert min(plain["coverage"].values()) < 0.97  # 0.965 / 0.959: the rungs fold over the edges


@pytest.mark.xfail(strict=True, reason=(
    "measured on the block 4 x 2 x 0.4 with a 1 x 1 hole (8,160 vertices), 24 + 24 at 200 mm: its rims "
    "turn square corners, 27 degrees off the leaves at most once straightened; with them straightened "
    "the h spread was 3.81, the v coverage 0.956 and the marks 1.30 mm apart; with pinched strips eased "
    "apart the strips not straightened are kept (shortfall 0.73 against 1.03): spread 2.72 / 2.28, marks "
    "0.22 mm, distance 0.75%, but the v coverage 0.968 and 16 v rungs under 3 mm beyond the tapers"))
def test_a_block_with_a_square_hole_meets_the_papers_targets():
    V, F = holed_block(h=0.05, nz=8)
    cmap, _ = scaled_to_size(conformal_map(V, F), 200.0)
    rep = build_strips(cmap, 24, 24, min_width=3.0).report
    for f in "hv":
        assert rep["rung_widths_mm"][f]["spread"] <= 3.0, f
        assert 0.97 <= rep["coverage"][f] <= 1.03, f
        assert rep["min_width"]["narrow_rungs_beyond_tapers"][f] == 0, f
    assert rep["marks_apart_mm"]["max"] <= 1.0
    assert rep["distance_to_mesh_mm"]["max_rel_diagonal"] <= 0.015
