"""Strips on the real meshes of ../shared/data/meshes, through the real conformal core."""
from __future__ import annotations

import numpy as np
import pytest

from geometry.conformal import conformal_map
from geometry.strips import build_strips
from tests.geometry.strip_checks import assert_crossings_paired
from tests.shared_data import needs_shared_meshes, shared_mesh

pytestmark = needs_shared_meshes


def _map(name):
    V, F, entry = shared_mesh(name)
    return conformal_map(V, F, corners=entry.get("corners"))


@pytest.fixture(scope="module")
def sophie():
    return _map("sophie_quad")


@pytest.fixture(scope="module")
def kitten():
    return _map("kitten")


def _diag(cmap):
    return float(np.linalg.norm(np.ptp(cmap.V, axis=0)))


def _check_woven(ss):
    """Every crossing on both partners (opposite sides), every outline simple, joins paired."""
    seen = assert_crossings_paired(ss)
    assert seen == 2 * ss.report["crossings"] == 2 * ss.n_h * ss.n_v
    labels = [j["label"] for s in ss.strips for j in s.joins]
    assert all(labels.count(x) == 2 for x in labels)  # every join has its two ends


def test_sophie_with_its_corners(sophie):
    ss = build_strips(sophie, 24, 24)
    rep = ss.report
    assert (rep["h"], rep["v"]) == (24, 24)
    assert not rep["closed"]["h"] and not rep["closed"]["v"]
    _check_woven(ss)
    assert all(s.joins == [] for s in ss.strips)  # open strips end at the boundary
    assert 0.97 <= rep["coverage"]["h"] <= 1.03 and 0.97 <= rep["coverage"]["v"] <= 1.03
    d = rep["distance_to_mesh_mm"]
    diag = _diag(sophie)
    assert d["mean"] < 1e-3 * diag and d["p99"] < 1e-2 * diag
    # The check: the quad surface within 1% of the diagonal at 24 strips per family. The
    # strips over the nose are narrowed (their flat quads would sag 1.7% of the diagonal at even
    # mean widths); where the surface allows it the widths stay even.
    assert d["max"] < 1e-2 * diag
    lim = rep["sag_limit"]
    for fam in "hv":
        assert rep["width_spread"][fam]["conformal_steps"] > 1.5
        assert lim[fam]["strips_needed"] <= 24 and 0 < lim[fam]["narrowed_fraction"] < 1
    assert rep["flatten_error_max"] < 1e-9 and rep["flatten_diagonal_error_max"] < 0.2
    # The rectangle's corners are the corners of the outermost crossings.
    P = ss.crossings.points[ss.crossings.pid[[0, -1, -1, 0], [0, 0, -1, -1]]]
    assert np.linalg.norm(P - sophie.V[sophie.corners], axis=1).max() < 1e-6 * diag


def test_sophie_even_mean_widths(sophie):
    # Even widths: cut lines placed by the mean width even out the strips that equal conformal
    # steps leave 1.7 to 1.9 apart (whatever the curvature: the nose's strips then sag more).
    ss = build_strips(sophie, 24, 24, equalize="mean")
    rep = ss.report
    for fam in "hv":
        assert rep["width_spread"][fam]["conformal_steps"] > 1.5
        assert rep["width_spread"][fam]["placed"] < 1.01
    assert 0.97 <= rep["coverage"]["h"] <= 1.03 and 0.97 <= rep["coverage"]["v"] <= 1.03
    _check_woven(ss)


def test_sophie_even_greatest_widths_stay_within_one_percent(sophie):
    # Spacing the cut lines for even greatest widths narrows the strips where the map stretches
    # (the nose), which keeps the quads within 1% of the diagonal at 24 strips per family.
    ss = build_strips(sophie, 24, 24, equalize="max")
    assert ss.report["distance_to_mesh_mm"]["max"] < 1e-2 * _diag(sophie)
    _check_woven(ss)


def test_sophie_with_40_strips_stays_within_one_percent(sophie):
    ss = build_strips(sophie, 40, 40)
    assert ss.report["distance_to_mesh_mm"]["max"] < 1e-2 * _diag(sophie)
    _check_woven(ss)


def test_kitten_closed_loops(kitten):
    ss = build_strips(kitten, 24, 24)
    rep = ss.report
    assert rep["closed"] == {"h": True, "v": True}
    assert abs(rep["crossing_angle_deg"] - 90) < 1.0  # the Kitten's lattice is nearly rectangular
    _check_woven(ss)
    assert rep["weave"]["conflicts"] == 0
    for s in ss.strips:
        assert s.closed
    d = rep["distance_to_mesh_mm"]
    diag = _diag(kitten)
    assert d["mean"] < 2e-3 * diag and d["p99"] < 1e-2 * diag
    assert d["max"] < 1.5e-2 * diag  # 2.9% when the curvature estimate placed the cut lines
    assert 0.97 <= rep["coverage"]["h"] <= 1.03 and 0.97 <= rep["coverage"]["v"] <= 1.03
    # The curvature estimate cannot be met at 24 per family (it asks for ~100 h strips: it grows
    # without bound where a strip is as wide as the surface is round), so both families are placed
    # by the measured sag of their rungs: the v strips within the tolerance, the h strips at the
    # smallest sag 24 of them can keep.
    lim = rep["sag_limit"]
    assert lim["h"]["placement"] == lim["v"]["placement"] == "measured"
    assert lim["h"]["strips_needed_estimated"] > 50 and lim["h"]["strips_needed"] > 24
    assert lim["v"]["strips_needed"] <= 24 and lim["v"]["tolerance_used_rel_diagonal"] <= 0.01
    assert rep["distance_by_family_mm"]["v"]["max"] < 1e-2 * diag


@pytest.mark.xfail(strict=True, reason="not reachable with 24 h strips: a strip's flat rungs span it from "
                   "leaf to leaf, and no placement of 24 h cut lines keeps every rung within 1% of the "
                   "mesh (geometry.strips.bounds on a 256 x 768 grid of the surface: at least 26 h strips "
                   "are needed, and 24 cannot keep the rungs below 1.03% of the diagonal; "
                   "strips/test_bounds.py checks it); measured: h 1.28%, v 0.94%, p99 0.80%, coverage "
                   "h 0.976, v 0.985 (30 h x 24 v: 0.93%, see the next test)")
def test_kitten_within_one_percent_at_24_strips(kitten):
    rep = build_strips(kitten, 24, 24).report
    assert rep["distance_to_mesh_mm"]["max"] < 1e-2 * _diag(kitten)
    assert 0.97 <= rep["coverage"]["h"] <= 1.03 and 0.97 <= rep["coverage"]["v"] <= 1.03


def test_kitten_within_one_percent_with_the_h_strips_it_needs(kitten):
    # The Kitten's h strips are 2.17 times as wide as its v strips in the conformal image (the
    # torus modulus): with 30 of them (the measured placement asks for 27 at the rungs' 1%) the
    # whole quad surface is within 1% of the diagonal.
    ss = build_strips(kitten, 30, 24)
    rep = ss.report
    assert rep["distance_to_mesh_mm"]["max"] < 1e-2 * _diag(kitten)
    assert 0.97 <= rep["coverage"]["h"] <= 1.03 and 0.97 <= rep["coverage"]["v"] <= 1.03
    assert rep["weave"]["conflicts"] == 0
    _check_woven(ss)


def test_sophie_annulus_closed_around_and_open_across():
    cmap = _map("sophie_annulus")
    ss = build_strips(cmap, 16, 24)
    rep = ss.report
    closed = rep["closed"]
    assert closed["h"] != closed["v"]  # one family goes around the annulus, the other across
    _check_woven(ss)
    for s in ss.strips:
        if s.closed:  # a loop (or a piece of one): both ends join the same strip
            assert len(s.joins) == 2
            assert all(j["label"].split(".J")[0] == f"{s.family}{s.index}" for j in s.joins)
        else:
            assert s.joins == []
    # Measured h 0.985, v 0.975 (what is missing is the flat quads' area over the curved face,
    # not gaps: no face centroid lies a third of a strip width beside them, measured).
    assert 0.97 <= rep["coverage"]["h"] <= 1.03 and 0.97 <= rep["coverage"]["v"] <= 1.03
    assert rep["distance_to_mesh_mm"]["mean"] < 2e-3 * _diag(cmap)


def test_sophie_annulus_with_a_hole_in_the_cheek():
    # Three boundaries on a real curved face: a bordered map, traced, with a zero. The boundary
    # cells follow the scanned boundary (coverage 0.846 before they did, measured 0.960 now; the
    # rest is the flat quads' area over the curve), without standing farther off the surface.
    from tests.geometry import meshes
    V, F, _ = shared_mesh("sophie_annulus")
    c = V[F].mean(axis=1)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    centre = V.mean(axis=0)
    cheek = c[np.argmin(np.abs(c[:, 0] - (centre[0] + 0.18 * np.ptp(V[:, 0]))) + np.abs(c[:, 1] - centre[1]))]
    cmap = conformal_map(*meshes.cut_hole(V, F, cheek, 0.06 * diag))
    assert cmap.case == "bordered" and len(cmap.zero_vertices) == 1
    ss = build_strips(cmap, 16, 16)
    rep = ss.report
    assert rep["branching"]["boundary_filled"] > rep["branching"]["boundary_cells"] // 2
    assert 0.955 <= rep["coverage"]["h"] <= 1.03 and 0.955 <= rep["coverage"]["v"] <= 1.03
    assert rep["distance_to_mesh_mm"]["max_rel_diagonal"] < 0.016  # 0.0153, as before the fill
    assert rep["flatten_error_max"] < 1e-8
    assert_crossings_paired(ss, atol=1e-9)
