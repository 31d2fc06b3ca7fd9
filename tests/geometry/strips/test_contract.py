"""The strips' contract (issue 23), judged on ``strips.json`` as written, by the tests' own measure
(:mod:`tests.geometry.strip_file_checks`: shapely on the outlines, numpy rung widths on the quads).

The shapes are genus-1 parts no strip parameter was tuned on (:mod:`tests.geometry.strips.untuned_shapes`),
at the issue's 24 + 24 strips, 200 mm and a 3 mm minimum width.
"""
from __future__ import annotations

import numpy as np
import pytest

from geometry.conformal import conformal_map
from geometry.errors import InputError
from geometry.strips.contract import contract_faults, outline_fault, overlap_fault
from geometry.strips.repair import width_segments
from rig.strips_stage import write_strips

from tests.geometry.strip_file_checks import check_strips_doc, read_doc

from .untuned_shapes import SHAPES, shape


@pytest.fixture(scope="module")
def untuned(tmp_path_factory):
    """Each untuned shape through the strips stage at 24 + 24, 200 mm, min width 3: its strips.json."""
    docs = {}
    for name in SHAPES:
        V, F = shape(name)
        out = tmp_path_factory.mktemp(name)
        summary = write_strips(conformal_map(V, F), out, strips=24, strips_v=24, size=200.0, min_width=3.0)
        docs[name] = (read_doc(out / "strips.json"), summary)
    return docs


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_untuned_genus_one_shapes_keep_the_contract_as_written(untuned, name):
    doc, summary = untuned[name]
    figures = check_strips_doc(doc, min_width=3.0)
    assert figures["bad_outlines"] == [] and figures["overlapping"] == []
    # No rung under the minimum beyond the last three at each end (the issue allows 0.1% to miss;
    # the repairs leave none).
    narrow, total = figures["rungs_under_min"], figures["rungs_beyond_ends"]
    assert narrow <= 0.001 * total, (narrow, total, figures["under_min"][:3])
    assert narrow == 0, figures["under_min"][:3]
    assert figures["problems"] == [], figures["problems"][:5]
    for f in "hv":
        assert figures["spread"][f]["spread"] <= 3.0, figures["spread"]
    assert summary["contract"]["broken"] == 0


def test_the_twisted_band_is_repaired_and_says_how(untuned):
    """The half-twisted band left 14 rungs under 3 mm beyond the tips before the contract (0.98 mm
    at the narrowest): now each such strip says what was done to it."""
    doc, summary = untuned["twisted_band"]
    repairs = summary["repairs"]
    assert repairs and all(r["how"] and r["strip"] for r in repairs)
    ids = {s["id"] for s in doc["strips"]}
    for r in repairs:  # every repaired strip is in the file, whole or as its pieces
        assert any(i == r["strip"] or i.startswith(r["strip"]) for i in ids)


def _band(widths, step=10.0):
    """A flat strip along x whose rungs (across y) have the given widths, ``(n, 4, 2)``."""
    w = np.asarray(widths, float)
    x = np.arange(len(w)) * step
    return np.asarray([[[x[i], 0], [x[i + 1], 0], [x[i + 1], w[i + 1]], [x[i], w[i]]] for i in range(len(w) - 1)])


def test_width_repairs_keep_tips_cut_pinches_and_leave_out_tails():
    # a tip (0, 1, 2 at the start: may taper), a pinch (2 at rung 5), a short narrow run (rungs 8-9)
    # and a thin tail (rungs 13 to the end: beyond the last three, rungs 13 and 14 are under 3 mm)
    Q = _band([0, 1, 2, 5, 5, 2, 5, 5, 1, 1, 5, 5, 5, 1, 1, 1, 1, 0])
    segments, dropped = width_segments(Q, False, 3.0)
    # the pinch and the short run are cut in their middle (each part ends in a tip of at most 3
    # narrow rungs); the tail keeps a tip of three rungs, the rest is left out: the strip ends earlier
    assert [(a, b) for a, b, *_ in segments] == [(0, 5), (5, 8), (8, 15)]
    assert [k for *_, k0, k1 in segments for k in (k0, k1)] == ["end", "pinch", "pinch", "pinch", "pinch", "end"]
    assert [(a, b, why) for a, b, _, why in dropped] == [(5, 5, "pinch"), (8, 8, "pinch"), (15, 17, "run")]
    for a, b, *_ in segments:  # each part keeps the contract on its own
        r = np.r_[np.linalg.norm(Q[a:b, 3] - Q[a:b, 0], axis=1), np.linalg.norm(Q[b - 1, 2] - Q[b - 1, 1])]
        assert (r[3:-3] >= 3.0).all()
    # a long waist (7 rungs under 3 mm): each side keeps a tip, the quads between are left out
    segments, dropped = width_segments(_band([5, 5, 5, 1, 1, 1, 1, 1, 1, 1, 5, 5, 5, 5]), False, 3.0)
    assert [(a, b) for a, b, *_ in segments] == [(0, 5), (7, 13)] and [(a, b) for a, b, *_ in dropped] == [(5, 7)]
    # a closed loop: every rung counts, the seam too: a narrow seam is opened (its ends are tips)
    segments, dropped = width_segments(_band([2, 5, 5, 5, 5, 5, 2]), True, 3.0)
    assert [(a, b, k0, k1) for a, b, k0, k1 in segments] == [(0, 6, "gap", "gap")]
    assert width_segments(_band([2, 5, 5, 5, 5, 5, 2]), False, 3.0)[1] == []  # open: those are tips


def test_the_contract_sees_a_crossed_outline_a_fold_and_a_lost_crossing():
    bowtie = np.array([[0, 0], [2, 2], [2, 0], [0, 1]], float)
    assert "crosses itself" in outline_fault(bowtie)
    assert outline_fault(np.array([[0, 0], [1, 0], [2, 0]], float)) == "the outline encloses no area"
    Q = _band([5, 5, 5])
    flipped = Q.copy()
    flipped[1] = flipped[1][[0, 3, 2, 1]]  # a quad laid the wrong way round
    assert overlap_fault(Q, np.ones(len(Q), bool)) is None
    assert "folded over" in overlap_fault(flipped, np.ones(len(Q), bool))

    from types import SimpleNamespace as S
    a = S(id="h0", family="h", closed=False, joins=[], crossings=[{"with": "v0", "cell": 0, "over": True}],
          quads2d=Q, quads3d=np.concatenate([Q, np.zeros(Q.shape[:2] + (1,))], -1), outline2d=None, diag02=None)
    from geometry.strips.flatten import strip_outline
    a.outline2d = strip_outline(Q)
    b = S(**{**vars(a), "id": "v0", "family": "v", "crossings": []})
    faults = contract_faults([a, b], 3.0)
    assert list(faults) == ["h0"] and faults["h0"][0][0] == "crossing"


def test_a_strip_set_the_contract_refuses_names_a_count_that_keeps_it(monkeypatch, tmp_path):
    """Where no repair holds, nothing is written and the error names a count it built and checked."""
    import rig.strips_stage as stage

    V, F = shape("flat_ring")
    cmap = conformal_map(V, F)
    real = stage.build_strips
    calls = []

    def build(cmap, strips, strips_v, **kw):
        ss = real(cmap, strips, strips_v, **kw)
        calls.append(strips)
        if strips == 24:  # the count asked for: one strip made to cross itself
            s = ss.strips[0]
            q = s.quads2d.copy()
            q[len(q) // 2] = q[len(q) // 2][[1, 0, 3, 2]]
            s.quads2d = q
        return ss

    monkeypatch.setattr(stage, "build_strips", build)
    with pytest.raises(InputError) as err:
        write_strips(cmap, tmp_path / "out", strips=24, strips_v=24, size=200.0, min_width=3.0)
    assert "--strips 12 --strips-v 12" in err.value.hint and calls == [24, 12]
    assert not (tmp_path / "out" / "strips.json").exists()
