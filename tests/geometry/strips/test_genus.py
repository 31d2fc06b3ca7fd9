"""Higher genus: leaves traced across the cut, strips that fork at the zeros."""
from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon

from geometry.conformal import conformal_map
from geometry.mesh_distance import point_triangle_distance
from geometry.strips import build_strips
from geometry.strips.quads import quad_triangles
from tests.geometry.strip_checks import assert_crossings_paired
from tests.shared_data import shared_mesh


@pytest.fixture(scope="module")
def eight():
    V, F, _ = shared_mesh("eight")
    return conformal_map(V, F)


def test_genus_two_strips_fork_at_the_two_zeros(eight):
    assert eight.case == "higher_genus" and len(eight.zero_vertices) == 2
    ss = build_strips(eight, 16, 16)
    rep = ss.report
    # The quads leave exactly one open cell around each (simple) zero: Euler -2 = quads' count + 2.
    assert rep["branching"]["zeros"] == 2 and rep["branching"]["open_cells"] == 2
    n = assert_crossings_paired(ss, atol=1e-9)
    floats = 0
    for s in ss.strips:
        seq = [c["over"] for c in s.crossings] + ([s.crossings[0]["over"]] if s.closed else [])
        floats += sum(x == y for x, y in zip(seq[:-1], seq[1:]))
    assert n == 2 * rep["crossings"]
    # The spacing is chosen so every period spans an even number of cells: then the plain weave
    # closes around every loop of the surface, with no float anywhere.
    assert rep["period_rounding"]["odd_periods"] == 0
    assert floats == rep["weave"]["conflicts"] == 0
    # Open strips end at a fork, labelled with the zero they end at, near it.
    zeros = eight.V[eight.zero_vertices]
    open_ = [s for s in ss.strips if not s.closed]
    assert open_ and any(s.closed for s in ss.strips)
    for s in open_:
        assert [j["end"] for j in s.joins] == ["start", "end"]
        for j, rung in zip(s.joins, (s.quads3d[0][[0, 3]], s.quads3d[-1][[1, 2]])):
            if ".J" in j["label"]:  # a cut where the flattening would overlap itself: its two ends
                assert j["label"].split(".J")[0] == f"{s.family}{s.index}"
                continue
            fam, z = j["label"].split(".Z")
            assert fam == s.family
            k = int(z) - 1
            w = np.linalg.norm(rung[1] - rung[0])
            assert np.linalg.norm(zeros[k] - rung.mean(axis=0)) < 3 * w
    # Every fork label is shared by the pieces that meet there (at least 2 ends per family).
    labels = [j["label"] for s in open_ for j in s.joins]
    assert all(labels.count(x) >= 2 for x in labels)
    assert rep["flatten_error_max"] < 1e-9
    assert rep["coverage"]["h"] > 0.85
    # The hole around each zero is closed by the forking strips' caps: nothing of the surface is
    # left far from the quads of either family.
    assert rep["branching"]["capped"] == 2
    assert rep["coverage"]["h"] > 0.95 and rep["coverage"]["v"] > 0.95
    from geometry.mesh_distance import MeshDistance
    from geometry.strips.quads import quad_triangles
    centroids = eight.V[eight.F].mean(axis=1)
    for fam in "hv":
        T = np.concatenate([quad_triangles(s.quads3d, s.diag02).reshape(-1, 3, 3)
                            for s in ss.strips if s.family == fam])
        far = MeshDistance(T.reshape(-1, 3), np.arange(3 * len(T)).reshape(-1, 3))(centroids)
        cell = float(np.median(np.linalg.norm(T[:, 1] - T[:, 0], axis=1)))
        assert far.max() < 0.4 * cell  # a hole of one cell leaves points half a cell away
    assert rep["distance_to_mesh_mm"]["mean"] < 5e-3 * np.linalg.norm(np.ptp(eight.V, axis=0))


def test_genus_four_has_one_open_cell_per_zero():
    V, F, _ = shared_mesh("fertility")
    cmap = conformal_map(V, F)
    even = []
    for n in (16, 24):
        ss = build_strips(cmap, n, n)
        rep = ss.report
        assert rep["branching"]["open_cells"] == len(cmap.zero_vertices) == 6
        # Every open cell is closed by the caps of the strips forking there, flattened exactly.
        assert rep["branching"]["capped"] == 6
        assert rep["flatten_error_max"] < 1e-6
        for s in ss.strips:
            assert Polygon(s.outline2d).is_valid
        # Floats (where the alternation cannot close) are counted exactly where they are; with
        # every period an even number of cells there are none.
        floats = 0
        for s in ss.strips:
            seq = [c["over"] for c in s.crossings] + ([s.crossings[0]["over"]] if s.closed else [])
            floats += sum(x == y for x, y in zip(seq[:-1], seq[1:]))
        assert floats == rep["weave"]["conflicts"]
        if rep["period_rounding"]["odd_periods"] == 0:
            assert floats == 0
            even.append(n)
    assert even  # a spacing with all eight periods even was found for at least one count


def test_pair_of_pants_is_traced_not_framed():
    # A pair of pants maps with two periods along one line (its boundaries are all leaves): no
    # frame closes both families, so its strips are traced like higher genus (this used to ask
    # the frame for billions of crossings).
    from tests.geometry import meshes
    V, F = meshes.holed_plate()
    cmap = conformal_map(V, F)
    P = np.asarray(cmap.periods)
    assert cmap.case == "bordered" and abs((np.conj(P[0]) * P[1]).imag) < 1e-6 * abs(P[0] * P[1])
    rep = build_strips(cmap, 16, 16).report
    assert rep["branching"]["boundary_cells"] > 0
    # The boundary cells follow the boundary, corners included (0.926 before, chords cut them off;
    # measured 1.00004: the plate is tiled, its area known from the mesh).
    assert 0.995 < rep["coverage"]["h"] < 1.005 and 0.995 < rep["coverage"]["v"] < 1.005
    assert rep["distance_to_mesh_mm"]["max_rel_diagonal"] < 0.01


def _exact_distance(points, T):
    """Distance from each point to the nearest of the triangles ``T (t, 3, 3)``, by brute force."""
    out = np.empty(len(points))
    for a in range(0, len(points), 256):
        p = points[a:a + 256]
        P = np.repeat(p, len(T), axis=0)
        R = np.tile(T, (len(p), 1, 1))
        out[a:a + 256] = point_triangle_distance(P, R[:, 0], R[:, 1], R[:, 2]).reshape(len(p), -1).min(axis=1)
    return out


def test_pair_of_pants_leaves_nothing_uncovered():
    # The plate with two holes: its zero lies between the holes, and its neighbourhood reaches
    # both of them; its outer corners are corners of the boundary. Every face of the mesh lies
    # under the quads of each family (the plate is flat: covered means at distance 0), and the
    # quads of a family do not overlap.
    from shapely.ops import unary_union
    from tests.geometry import meshes
    V, F = meshes.holed_plate()
    cmap = conformal_map(V, F)
    ss = build_strips(cmap, 16, 16)
    rep = ss.report
    assert rep["branching"]["boundary_filled_at_zeros"] == 2  # the two chords across the zero
    assert rep["flatten_error_max"] < 1e-9
    width = rep["width_mm"]["mean"]
    centroids = V[F].mean(axis=1)
    assert_crossings_paired(ss, atol=1e-9)
    for fam in "hv":
        T = np.concatenate([quad_triangles(s.quads3d, s.diag02).reshape(-1, 3, 3)
                            for s in ss.strips if s.family == fam])
        area = 0.5 * np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
        T = T[area > 1e-12 * width * width]  # a quad that is a triangle folds into one and a line
        # Before the boundary cells followed the boundary, faces at the outer corners and between
        # the holes lay 1.3 to 1.5 strip widths from the quads; measured now 0 (to rounding).
        assert _exact_distance(centroids, T).max() < 0.01 * width
        polys = [Polygon(t[:, :2]) for t in T]
        total = sum(p.area for p in polys)
        assert total - unary_union(polys).area < 1e-9 * total  # no overlaps (measured 1e-15)


def test_genus_two_strips_of_the_even_form_tile_and_report_the_spread(eight):
    # The eight's map uses the form chosen for even widths (the default on genus 2).
    assert "form_choice" in eight.info and int(eight.zero_multiplicities.sum()) == 2
    ss = build_strips(eight, 16, 16)
    rep = ss.report
    assert 0.95 <= rep["coverage"]["h"] <= 1.03 and 0.95 <= rep["coverage"]["v"] <= 1.03
    assert_crossings_paired(ss, atol=1e-9)
    ws = rep["width_spread"]
    assert ws["equalized"] == "form" and len(ws["coefficients"]) == 2
    for fam in "hv":
        assert 1 < ws[fam]["after"] <= ws[fam]["before"]
        assert ws["measured"][fam] == rep["strip_width_spread"][fam]
        assert ws["measured_local"][fam] > 1  # p95 / p5 of the flattened quads' widths
    # The built strips' mean widths are more even than with the default form (measured max/min:
    # h 2.82 -> 1.81, v 1.78 -> 1.32).
    old = build_strips(conformal_map(eight.V, eight.F, form="uniform"), 16, 16).report
    assert old["width_spread"]["equalized"] is False
    for fam in "hv":
        assert rep["strip_width_spread"][fam] < old["strip_width_spread"][fam]
