"""Issue 15 on the real meshes at --size 200 and 24 strips per family: every topology runs, marks
meet, and the flattening report is honest. Truths: the meshes themselves (closest points by
Open3D's own raycasting scene, not the pipeline's distance code)."""
from __future__ import annotations


import numpy as np
import pytest

from geometry.strips import build_strips
from rig.strips_stage import scaled_to_size
from tests.geometry.strip_checks import assert_crossings_paired
from tests.geometry.strips.test_build_real import _map
from tests.shared_data import needs_shared_meshes

pytestmark = needs_shared_meshes


def _strips(name, **kw):
    cmap, _ = scaled_to_size(_map(name), 200.0)
    return build_strips(cmap, 24, 24, **kw)


def _closest_on_mesh(V, F, P):
    import open3d as o3d
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(V, np.float32)), o3d.core.Tensor(np.asarray(F, np.uint32)))
    return scene.compute_closest_points(o3d.core.Tensor(np.asarray(P, np.float32)))["points"].numpy()


def _marks_apart(ss):
    """Per crossing, the distance between its two marks carried to the mesh by closest points."""
    by_id = {s.id: s for s in ss.strips}
    a, b = [], []
    for s in ss.strips:
        if s.family == "h":
            for c in s.crossings:
                (d,) = [d for d in by_id[c["with"]].crossings if d["cell"] == c["cell"]]
                a.append(c["at3d"])
                b.append(d["at3d"])
    return np.linalg.norm(_closest_on_mesh(ss.V, ss.F, a) - _closest_on_mesh(ss.V, ss.F, b), axis=1)


@pytest.fixture(scope="module")
def kitten():
    return _strips("kitten")


@pytest.fixture(scope="module")
def bimba():
    return _strips("bimba")


def test_bimba_closed_genus_0_runs_and_says_what_it_did(bimba):
    rep = bimba.report
    assert (rep["h"], rep["v"]) == (24, 24)
    assert_crossings_paired(bimba)
    # Both families are placed by the measured sag (its grid no longer drawn into the crushed faces
    # of the ear, its h strip on the flat base measured, not refused for being wide); a placement
    # that could not be used would be named in a note that says what was done instead.
    notes = rep.get("placement_notes", [])
    assert all("instead" in n for n in notes)
    for f in "hv":
        assert rep["sag_limit"][f]["placement"] in ("measured", "even mean widths")
        if rep["sag_limit"][f]["placement"] == "even mean widths":
            assert any(n.startswith(f"{f} strips") for n in notes)
    assert [rep["sag_limit"][f]["placement"] for f in "hv"] == ["measured", "measured"]
    assert 0.9 <= rep["coverage"]["h"] <= 1.03 and 0.9 <= rep["coverage"]["v"] <= 1.03


def test_kitten_marks_meet_within_a_millimetre(kitten):
    # Issue 15: 1.84 mm apart before (each strip marked its own quad's closest point).
    apart = _marks_apart(kitten)
    assert len(apart) == 24 * 24
    assert apart.max() <= 1.0
    assert kitten.report["marks_apart_mm"]["max"] == pytest.approx(apart.max(), abs=1e-3)
    # Each mark stays on its own paper: its flattened point is inside the flattened strip.
    from shapely.geometry import Point, Polygon
    for s in kitten.strips:
        poly = Polygon(s.outline2d).buffer(1e-6)
        assert all(poly.contains(Point(c["at2d"])) for c in s.crossings)


def test_bimba_marks_mostly_meet(bimba):
    # Without the minimum width its quads stand up to 1.3% of the diagonal off the bust: the marks
    # meet within a millimetre at all but one crossing (measured: 1.03 mm in the first h strip, the
    # cap round the puncture away from the base, whose paper stands 2 mm off there, and a mark must
    # stay in its cell). With the paper's minimum width all of them do (below).
    apart = _marks_apart(bimba)
    assert np.percentile(apart, 99) <= 1.0


@pytest.fixture(scope="module")
def sophie():
    return _strips("sophie_quad")


@pytest.mark.parametrize("name", ["kitten", "sophie"])
def test_what_is_cut_keeps_the_quads_sides_within_a_tenth_of_a_percent(name, request):
    from geometry.strips.export import strips_json
    ss = request.getfixturevalue(name)
    worst = 0.0
    for s in strips_json(ss)["strips"]:
        Q3, Q2 = np.array(s["quads3d"]), np.array(s["quads2d"])
        for i, j in ((0, 1), (1, 2), (2, 3), (3, 0)):
            l3 = np.linalg.norm(Q3[:, j] - Q3[:, i], axis=1)
            l2 = np.linalg.norm(Q2[:, j] - Q2[:, i], axis=1)
            real = l3 > 1e-3
            worst = max(worst, float((np.abs(l2 - l3)[real] / l3[real]).max()))
        # The outline is the quads' sides: its points are the written corners.
        out = np.array(s["outline2d"])
        corners = np.concatenate([Q2[:, 0], Q2[:, 1], Q2[:, 2], Q2[:, 3]])
        assert np.abs(out[:, None] - corners[None]).max(axis=-1).min(axis=1).max() < 1e-9
    assert worst <= 1e-3  # 0.16% on the Kitten at 4 decimals (issue 15)
    fl = ss.report["flattening"]
    assert fl["sides"]["within"] and fl["sides"]["max"] == pytest.approx(worst, rel=0.05, abs=1e-7)


def test_sophie_reports_how_much_the_paper_must_fold(sophie):
    # The free diagonal of each quad lies longer flat than in 3D by the quad's nonplanarity
    # (issue 15: up to 6% on Sophie); computed here from the quads themselves.
    worst = 0.0
    for s in sophie.strips:
        Q3, Q2 = s.quads3d, s.quads2d
        a, b = np.where(s.diag02, 1, 0), np.where(s.diag02, 3, 2)
        r = np.arange(len(Q3))
        flat = np.linalg.norm(Q2[r, b] - Q2[r, a], axis=1)
        ok = flat > 1e-3
        worst = max(worst, float(((flat - np.linalg.norm(Q3[r, b] - Q3[r, a], axis=1))[ok] / flat[ok]).max()))
    fold = sophie.report["flattening"]["diagonals"]["fold"]
    assert fold["max"] == pytest.approx(worst, rel=1e-9)
    assert 0.01 < worst < 0.1
    st = sophie.report["flattening"]["stretched_crossings"]
    assert 0 < st["count"] < 24 * 24 and st["strain_max"] > st["threshold"]


# --- With the paper's minimum width (3 mm, the console's and the station's default) -----------------

PAPER = {}


def _paper(name):
    if name not in PAPER:
        PAPER[name] = _strips(name, min_width=3.0)
    return PAPER[name]


def _inner_rungs(ss, fam):
    """Flattened rung lengths of a family, an open strip's two end rungs (its tips) left out."""
    out = []
    for s in ss.strips:
        if s.family == fam:
            q = np.asarray(s.quads2d)
            r = np.concatenate([np.linalg.norm(q[:, 3] - q[:, 0], axis=1), np.linalg.norm(q[-1:, 2] - q[-1:, 1], axis=1)])
            out.append(r if s.closed else r[1:-1])
    return np.concatenate(out)


def _coverage(ss, fam):
    """Paper area of a family's folded quads over the mesh's area."""
    def area(T):
        return 0.5 * np.linalg.norm(np.cross(T[..., 1, :] - T[..., 0, :], T[..., 2, :] - T[..., 0, :]), axis=-1).sum()
    total = 0.0
    for s in ss.strips:
        if s.family == fam:
            Q, d = np.asarray(s.quads3d), np.asarray(s.diag02)
            a = np.where(d[:, None, None], Q[:, [0, 1, 2]], Q[:, [0, 1, 3]])
            b = np.where(d[:, None, None], Q[:, [0, 2, 3]], Q[:, [1, 2, 3]])
            total += area(a) + area(b)
    return total / area(np.asarray(ss.V)[np.asarray(ss.F)])


def _xfail(reason):
    return pytest.mark.xfail(strict=True, reason=reason)


SHAPES = ["kitten", "bimba", "sophie_quad", "eight"]


@pytest.mark.parametrize("name", SHAPES)
def test_paper_strips_are_at_least_3_mm_at_the_5th_percentile(name):
    ss = _paper(name)
    for fam in "hv":
        assert np.percentile(_inner_rungs(ss, fam), 5) >= 3.0, fam


@pytest.mark.parametrize("name", SHAPES)
def test_paper_strips_under_3_mm_are_under_a_hundredth_of_the_rungs(name):
    # Measured: Kitten 0.63%, Bimba 0.17%, Sophie 0.15%, Eight none (1.2% to 1.5% on the Kitten
    # with the minimum width alone).
    ss = _paper(name)
    r = np.concatenate([_inner_rungs(ss, fam) for fam in "hv"])
    assert (r < 3.0).mean() < 0.01


def test_the_kitten_says_where_it_took_twice_the_cut_lines():
    # 24 per family cannot be evened on the Kitten: the report says what was done instead, and
    # the strips come in 24 to 48 side by side, regrouped in fours into the asked ones elsewhere.
    rep = _paper("kitten").report
    assert rep["asked"] == {"h": 24, "v": 24} and (rep["h"], rep["v"]) == (48, 48)
    mw = rep["min_width"]
    for f in "hv":
        assert mw[f]["refined"] in ("halfway", "placed")
        assert any(n.startswith(f"{f} strips: 24 asked") and "instead" in n for n in rep["placement_notes"])
        lo, hi = mw[f]["side_by_side"]
        assert lo < 24 < hi <= 48  # merged where narrow, split where wide
        assert mw[f]["spread"] <= mw["even_widths"] == 3.0
    assert rep["quasi_conformal"]["max_angle_deg"] == 15.0


@pytest.mark.parametrize("name", [
    # Measured: the Kitten's rungs beyond the tapers 3 (h) + 11 (v) -> 3 + 0 with blocks of 32
    # round its tail, -> 0 + 0 with its one pinched h strip (2.2 mm between 7 mm ones) eased
    # apart; the Bimba's 2 + 2 -> 0 + 0 eased.
    "kitten",
    "bimba",
    "sophie_quad",  # 1 rung beyond a taper until the regrouping planned for 6% more than the minimum
    "eight"])
def test_no_paper_strip_is_narrower_than_3_mm_but_at_its_tips(name):
    """Tips: an open strip's end rung, and the rungs it widens through from there up to 3 mm."""
    from geometry.strips.widths import beyond_tapers
    ss = _paper(name)
    for fam in "hv":
        assert _inner_rungs(ss, fam).min() > 0, fam
        beyond = sum(int(beyond_tapers(s, 3.0).sum()) for s in ss.strips if s.family == fam)
        assert beyond == 0, (fam, beyond)


@pytest.mark.parametrize("name", [
    # Measured: Kitten 2.52 / 2.34 (7.49 / 3.95 with the minimum width alone), Bimba 2.49 / 2.45,
    # Sophie 2.04 / 2.58, Eight 2.06 / 2.13.
    "kitten",
    "bimba", "sophie_quad", "eight"])
def test_paper_widths_within_a_family_spread_at_most_3(name):
    ss = _paper(name)
    for fam in "hv":
        r = _inner_rungs(ss, fam)
        p5, p95 = np.percentile(r, [5, 95])
        assert p95 / p5 <= 3.0, (fam, p95 / p5)


def _but_bimba(reason):
    """The four shapes, the Bimba's figure expected to fail for ``reason`` (measured)."""
    return ["kitten", pytest.param("bimba", marks=_xfail(reason)), "sophie_quad", "eight"]


@pytest.mark.parametrize("name", _but_bimba(
    "coverage 0.961 / 0.961 with the even-width regrouping (its strips split where wide), 0.947 / 0.945 "
    "without it, 0.929 / 0.932 with even mean widths (all measured): not the caps round the punctures "
    "(their bands miss 0.2% of the area) but the flat rungs across the whole bust, which at 24 strips stand up "
    "to 1.2% (h) and 1.5% (v) of the diagonal off it: paper over mesh within 1 mm of it has 1.03 / 1.01 times "
    "that mesh's area, over mesh 1 to 3 mm off (38% / 30% of the bust) 0.84 / 0.86 times, further off 0.70 / "
    "0.68 times; and the scan's fine relief (a Taubin smoothing takes 1% of its area, 0.1% of the Kitten's); "
    "36 strips per family (no minimum width) cover 0.961, 48 0.966, 72 0.972; the punctures moved to the ends of each principal axis: 0.955 to 0.961"))
def test_paper_strips_cover_the_surface_once_per_family(name):
    ss = _paper(name)
    for fam in "hv":
        assert 0.97 <= _coverage(ss, fam) <= 1.03, fam


@pytest.mark.parametrize("name", SHAPES)
def test_paper_quads_stay_within_1_5_percent_of_the_diagonal(name):
    # Bimba: 1.32% measured (2.34% when its placement fell back to even mean widths).
    ss = _paper(name)
    from geometry.strips.quads import quad_triangles
    P = np.concatenate([quad_triangles(s.quads3d, s.diag02).mean(axis=2).reshape(-1, 3) for s in ss.strips])
    d = np.linalg.norm(_closest_on_mesh(ss.V, ss.F, P) - P, axis=1)
    assert d.max() <= 0.015 * np.linalg.norm(np.ptp(ss.V, axis=0))


@pytest.mark.parametrize("name", SHAPES)
def test_paper_marks_meet_within_a_millimetre(name):
    # Bimba: 0.89 mm measured (1.94 when its quads stood up to 7 mm off the bust).
    ss = _paper(name)
    assert _marks_apart(ss).max() <= 1.0


@pytest.mark.parametrize("name", SHAPES)
def test_paper_strips_weave_and_their_labels_pair(name):
    ss = _paper(name)
    assert_crossings_paired(ss)
    for s in ss.strips:
        over = [c["over"] for c in s.crossings]
        floats = sum(a == b for a, b in zip(over, over[1:]))
        assert floats == 0 or ss.report["weave"]["conflicts"] >= floats, s.id
    if name != "eight":  # the Eight's fork labels (h.Z1) name a zero that several ends meet
        labels = [j["label"] for s in ss.strips for j in s.joins]
        assert all(labels.count(x) == 2 for x in labels)
    fl = ss.report["flattening"]
    assert fl["sides"]["within"]


def test_traced_strips_too_narrow_for_paper_are_spaced_wider_and_say_so():
    """Genus 2 (traced leaves, which do not regroup): 40 + 40 strips on the Eight at 200 mm are
    2.8 mm at their narrowest; with the paper's minimum their cut lines are spaced wider."""
    from geometry.strips.widths import beyond_tapers
    cmap, _ = scaled_to_size(_map("eight"), 200.0)
    plain = build_strips(cmap, 40, 40)
    assert min(float(_inner_rungs(plain, f).min()) for f in "hv") < 3.0  # the case is real
    ss = build_strips(cmap, 40, 40, min_width=3.0)
    for fam in "hv":
        assert sum(int(beyond_tapers(s, 3.0).sum()) for s in ss.strips if s.family == fam) == 0, fam
    (note,) = [n for n in ss.report["placement_notes"] if "minimum width" in n]
    assert note.startswith("40 + 40 strips would be") and "spaced" in note
    assert ss.report["crossings"] < plain.report["crossings"]
    assert_crossings_paired(ss)
    assert ss.report["weave"]["conflicts"] == 0


def test_a_block_of_32_ends_its_strips_in_lettered_pairs():
    """The Bimba without the cut-line placement or the quasi-conformal map: a block of 32 ends 30
    strips at one junction (15 pairs; the labels once ran out at 8 letters)."""
    cmap, _ = scaled_to_size(_map("bimba"), 200.0)
    ss = build_strips(cmap, 24, 24, equalize=False, min_width=3.0, even_widths=3.0, quasi_conformal=0.0)
    labels = [j["label"] for s in ss.strips for j in s.joins]
    assert all(labels.count(x) == 2 for x in labels)
    tips = {x for x in labels if ".T" in x}
    assert any(x[-1] > "h" for x in tips)  # more than eight pairs at one junction
    assert ss.report["weave"]["conflicts"] == 0
    assert_crossings_paired(ss)
