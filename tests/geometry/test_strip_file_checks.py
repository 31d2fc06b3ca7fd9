"""The independent checks of strips.json (tests/geometry/strip_file_checks.py) against known truths:
hand-built files whose widths, overlaps and faults are known by construction."""
from __future__ import annotations

import json

import numpy as np
import pytest

from tests.geometry import strip_file_checks as chk


def _strip(sid, family, side_a, side_b, closed=False, crossings=()):
    """A strip dict as strips.json holds it, from its two sides (rung ends in order, ``(n, 2)``):
    quads ``a_k, a_k+1, b_k+1, b_k``, the outline side a forward then side b back."""
    a, b = np.asarray(side_a, float), np.asarray(side_b, float)
    quads = np.stack([a[:-1], a[1:], b[1:], b[:-1]], 1)
    z = np.zeros((len(quads), 4, 1))
    return {"id": sid, "family": family, "label": sid, "closed": closed, "joins": [],
            "quads3d": np.concatenate([quads, z], -1).tolist(), "quads2d": quads.tolist(),
            "outline2d": np.concatenate([a, b[::-1]]).tolist(), "crossings": list(crossings)}


def _rectangle(sid="h0", family="h", width=7.5, length=120.0, n=12, y0=0.0, **kw):
    x = np.linspace(0.0, length, n + 1)
    return _strip(sid, family, np.stack([x, np.full_like(x, y0)], 1), np.stack([x, np.full_like(x, y0 + width)], 1),
                  **kw)


def _doc(*strips):
    return {"units": "mm", "strips": list(strips)}


def test_a_straight_strip_measures_its_width():
    s = _rectangle(width=7.5, length=120.0, n=12)
    assert np.allclose(chk.rung_lengths(s), 7.5) and len(chk.rung_lengths(s)) == 13
    assert np.allclose(chk.across_widths(s), 7.5)
    assert chk.outline_problem(s) is None
    assert chk.quads_overlap_mm2(s) == 0.0 and chk.folded_quads(s) == []
    assert chk.outline_area_mismatch(s) < 1e-12
    figures = chk.check_strips_doc(_doc(s), min_width=3.0)
    assert figures["problems"] == []
    assert figures["narrowest_mm"] == pytest.approx(7.5) and figures["narrowest_strip"] == "h0"
    assert figures["spread"]["h"]["spread"] == pytest.approx(1.0)
    assert figures["rungs_beyond_ends"] == 13 - 2 * chk.TIP_RUNGS


def test_a_slanted_rung_is_no_wider_across():
    """A parallelogram strip 4 mm wide whose rungs lean 45 degrees: the rungs are 4 sqrt 2 long, the
    width across is 4."""
    x = np.linspace(0.0, 60.0, 7)
    s = _strip("h0", "h", np.stack([x, 0 * x], 1), np.stack([x + 4.0, 0 * x + 4.0], 1))
    assert np.allclose(chk.rung_lengths(s), 4.0 * np.sqrt(2))
    assert np.allclose(chk.across_widths(s)[1:-1], 4.0)


def test_a_bow_tie_outline_is_caught():
    s = _rectangle()
    P = np.asarray(s["outline2d"])
    P[[0, 1]] = P[[1, 0]]  # two points swapped: the outline crosses itself
    s["outline2d"] = P.tolist()
    assert "not simple" in chk.outline_problem(s)
    bow = dict(_rectangle(sid="v0", family="v"), outline2d=[[0, 0], [10, 10], [10, 0], [0, 10]])
    figures = chk.check_strips_doc(_doc(s, bow))
    assert figures["bad_outlines"] == ["h0", "v0"]
    assert any(p.startswith("v0: outline2d is not simple") for p in figures["problems"])


def test_a_strip_that_folds_back_over_itself_is_caught():
    """The strip runs 60 mm along x, then turns back over itself: its quads overlap by a known area."""
    x = np.concatenate([np.linspace(0, 60, 7), np.linspace(50, 30, 3)])
    a = np.stack([x, np.zeros_like(x)], 1)
    b = np.stack([x, np.full_like(x, 5.0)], 1)
    s = _strip("h3", "h", a, b)
    # quads 6, 7, 8 (x 60 -> 30, going back) lie on quads 5, 4, 3: three 10 x 5 mm rectangles
    assert chk.quads_overlap_mm2(s) == pytest.approx(150.0, rel=1e-9)
    figures = chk.check_strips_doc(_doc(s))
    assert "h3" in figures["overlapping"]


def test_a_folded_quad_is_caught():
    s = _rectangle(n=6)
    q = np.asarray(s["quads2d"])
    q[2, [1, 2]] = q[2, [2, 1]]  # quad 2 twisted into a bow-tie
    s["quads2d"] = q.tolist()
    assert chk.folded_quads(s) == [2]
    assert any("fold over themselves" in p for p in chk.check_strips_doc(_doc(s))["problems"])


def test_the_narrowest_rung_beyond_the_ends():
    """Rungs of 8 mm but for a pinch of 2 mm in the middle and a tip tapering to 0 at the start:
    the tip's rungs (the first three) do not count, the pinch does; in a closed strip the ends count."""
    x = np.linspace(0, 100, 11)
    w = np.full(11, 8.0)
    w[:3] = [0.0, 2.0, 4.0]
    w[6] = 2.0
    s = _strip("v1", "v", np.stack([x, 0 * x], 1), np.stack([x, w], 1))
    assert chk.narrowest_beyond_ends(s) == (pytest.approx(2.0), 6)
    figures = chk.check_strips_doc(_doc(s), min_width=3.0)
    assert figures["under_min"] == [("v1", pytest.approx(2.0))] and figures["rungs_under_min"] == 1
    assert "v1: 1 rung(s) under 3 mm" in figures["problems"][0]
    # a tail: the last four rungs narrow, so the fourth from the end is beyond the tip
    w2 = np.full(11, 8.0)
    w2[-4:] = 1.5
    tail = _strip("v2", "v", np.stack([x, 0 * x], 1), np.stack([x, w2], 1))
    assert chk.narrowest_beyond_ends(tail) == (pytest.approx(1.5), 7)
    loop = _strip("v3", "v", np.stack([x, 0 * x], 1), np.stack([x, w], 1), closed=True)
    assert chk.narrowest_beyond_ends(loop) == (pytest.approx(0.0), 0)
    assert chk.check_strips_doc(_doc(s), min_width=0.0)["under_min"] == []  # no minimum: no width problem


def test_the_spread_of_a_family():
    """Ten strips 2 mm wide and ten 6 mm wide: p5 2, p95 6, spread 3."""
    strips = [_rectangle(f"h{k}", width=2.0 if k < 10 else 6.0, y0=10.0 * k, n=10) for k in range(20)]
    sp = chk.family_spread(strips)["h"]
    assert sp["p5"] == pytest.approx(2.0) and sp["p95"] == pytest.approx(6.0) and sp["spread"] == pytest.approx(3.0)


def _crossing(partner, at3d, over, at2d=(5.0, 3.0)):
    return {"with": partner, "at3d": list(at3d), "at2d": list(at2d), "over": over}


def test_crossings_stand_on_both_partners():
    h = _rectangle("h0", crossings=[_crossing("v0", (5, 3, 0), True)])
    v = _rectangle("v0", family="v", crossings=[_crossing("h0", (5, 3, 0), False)])
    assert chk.crossing_problems([h, v])[0] == []
    assert chk.crossing_problems([h, v])[1]["crossings"] == 2
    # v0 does not name h0 back
    lone = dict(v, crossings=[])
    assert chk.crossing_problems([h, lone])[0] == ["h0: 1 crossings with v0, v0 has 0 with h0"]
    # both over
    both = dict(v, crossings=[_crossing("h0", (5, 3, 0), True)])
    assert "over on both strips" in chk.crossing_problems([h, both])[0][0]
    # the partner's mark at another place (a whole strip width away)
    far = dict(v, crossings=[_crossing("h0", (5, 3 + 9.0, 0), False)])
    assert chk.crossing_problems([h, far])[0][0] == ("h0: crossing with v0 at [5.0, 3.0, 0.0] is 9.00 mm along the "
                                                     "surface from v0's nearest mark (1.20 of the narrower strip's "
                                                     "median rung)")
    # the same 9 mm along the normal (the two families' quads a little apart): no fault
    lifted = dict(v, crossings=[_crossing("h0", (5, 3, 9.0), False)])
    assert chk.crossing_problems([h, lifted])[0] == []
    assert chk.crossing_problems([h, lifted])[1]["marks_apart_max_mm"] == pytest.approx(9.0)
    near = dict(v, crossings=[_crossing("h0", (5, 3 + 7.0, 0), False)])
    assert chk.crossing_problems([h, near])[0] == []
    # two strips 0.5 mm wide: marks 0.9 mm apart are nearer than a millimetre, 1.1 mm are not
    thin_h = _rectangle("h0", width=0.5, crossings=[_crossing("v0", (5, 0.25, 0), True, at2d=(5.0, 0.25))])
    for apart, faults in ((0.9, 0), (1.1, 1)):
        thin_v = _rectangle("v0", family="v", width=0.5,
                            crossings=[_crossing("h0", (5 + apart, 0.25, 0), False, at2d=(5.0, 0.25))])
        assert len(chk.crossing_problems([thin_h, thin_v])[0]) == 2 * faults
    # a partner that is not in the file
    assert chk.crossing_problems([h])[0] == ["h0: crossing with v0, which is not in the file"]


def test_a_mark_off_its_strip_is_caught():
    h = _rectangle("h0", crossings=[_crossing("v0", (5, 3, 0), True, at2d=(5.0, 9.5))])  # 2 mm above
    v = _rectangle("v0", family="v", crossings=[_crossing("h0", (5, 3, 0), False)])
    assert chk.marks_off_strip_mm(h) == pytest.approx(2.0)
    assert any("h0: a crossing mark lies 2.00 mm off the strip" == p
               for p in chk.check_strips_doc(_doc(h, v))["problems"])


def test_the_file_as_written(tmp_path):
    """Read from disk with plain JSON: the bow-tie is caught on the file's own coordinates."""
    good = _rectangle("h0")
    bad = dict(_rectangle("h1", y0=20.0), outline2d=[[0, 20], [120, 27.5], [120, 20], [0, 27.5]])
    path = tmp_path / "strips.json"
    path.write_text(json.dumps(_doc(good, bad)))
    figures = chk.check_strips_file(path, min_width=3.0)
    assert figures["bad_outlines"] == ["h1"] and figures["strips"] == 2


def test_sheets_written_by_layout(tmp_path):
    """A layout of two hand-built strips passes; an emptied or missing sheet file is caught."""
    from fabricate.layout import layout_job

    path = tmp_path / "strips.json"
    h = _rectangle("h0", crossings=[_crossing("v0", (60, 3.75, 0), True, at2d=(60, 3.75))])
    v = _rectangle("v0", family="v", y0=20.0, crossings=[_crossing("h0", (60, 3.75, 0), False, at2d=(60, 23.75))])
    path.write_text(json.dumps(_doc(h, v)))
    assert chk.check_strips_file(path, 3.0)["problems"] == []
    layout_job(path, tmp_path / "sheets")
    figures = chk.check_sheets(tmp_path / "sheets", strip_ids=["h0", "v0"])
    assert figures["problems"] == [] and figures["sheets"] == 1
    assert chk.check_sheets(tmp_path / "sheets", strip_ids=["h0", "v0", "v9"])["problems"] == \
        ["1 strips on no sheet: v9"]
    (tmp_path / "sheets" / "sheet_01.dxf").write_text("")
    (tmp_path / "sheets" / "sheet_01.gcode").unlink()
    problems = chk.check_sheets(tmp_path / "sheets")["problems"]
    assert problems == ["sheet_01.dxf: empty", "sheet_01.gcode: named by layout.json, not written"]
    assert chk.check_sheets(tmp_path / "nothing")["problems"][0].endswith("missing or empty")
