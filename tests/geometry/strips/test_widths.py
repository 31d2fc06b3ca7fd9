"""A minimum strip width by strips that end in pairs (geometry.strips.widths)."""
from __future__ import annotations

import numpy as np
import pytest

from geometry.conformal import conformal_map
from geometry.errors import InputError
from geometry.strips import build_strips
from geometry.strips.widths import merged_cells, plan_merges, square_blocks, strip_lines, strip_segments
from rig.strips_stage import scaled_to_size, strip_options
from tests.geometry.meshes import dumbbell
from tests.geometry.strip_checks import assert_crossings_paired


def test_one_narrow_strip_regroups_its_block_of_four_there():
    # 8 closed strips, 6 columns of one sub-quad; strip 5 is 1 wide in columns 2 and 3, all others 4.
    w = np.full((6, 8), 4.0)
    w[2:4, 5] = 1.0
    plan = plan_merges(w, 3.0, np.full(6, 2), True, True)
    assert plan["narrow_cells"] == 2 and plan["still_narrow"] == 0
    ((size, k0, active),) = plan["blocks"]
    assert size == 4 and 5 in (np.arange(k0, k0 + 4) % 8) and active.tolist() == [0, 0, 1, 1, 0, 0]
    col = np.repeat(np.arange(6), 2)  # two sub-quads per column
    lo, hi = strip_lines(plan["blocks"], 8, col, True, True)
    # Rungs 5, 6 and 7 lie inside the run (sub-quads 4 to 7): the block's outer strips take its
    # middle line there, the inner two collapse onto it; rungs 4 and 8 are the tapers' narrow ends.
    mid = (k0 + 2) % 8
    for r in (5, 6, 7):
        assert hi[k0, r] == mid and lo[(k0 + 3) % 8, r] == mid
        assert lo[(k0 + 1) % 8, r] == hi[(k0 + 1) % 8, r] == mid
        assert lo[(k0 + 2) % 8, r] == hi[(k0 + 2) % 8, r] == mid
    for r in (4, 8):
        assert np.all((hi - lo)[:, r] % 8 == 1)  # every strip one line wide
    # The inner two strips end at tips: quads 5 and 6 (both rungs collapsed) are gone, each is one
    # open piece from quad 7 round to quad 4 (whose tips are the triangles beside the tapers).
    segs = strip_segments(lo, hi, True)
    for k in ((k0 + 1) % 8, (k0 + 2) % 8):
        assert segs[k] == [(7, 17, False)]
    assert segs[k0] == [(0, 12, True)]
    # Their cells in the run merge into the outer strips' cells (cell j * nh + k).
    rep = merged_cells(6, 8, plan["blocks"], [])
    for j in (2, 3):
        assert rep[j * 8 + (k0 + 1) % 8] == j * 8 + k0 and rep[j * 8 + (k0 + 2) % 8] == j * 8 + (k0 + 3) % 8


def test_a_block_of_eight_where_a_pair_is_still_too_narrow():
    w = np.full((4, 16), 5.0)
    w[1, 4:12] = 1.0  # eight neighbours crowd: pairs of them are 2 wide, fours 4
    plan = plan_merges(w, 3.0, np.full(4, 3), False, False)
    assert plan["still_narrow"] == 0
    ((size, k0, active),) = [b for b in plan["blocks"] if b[0] == 8]
    assert k0 == 4 and active.tolist() == [False, True, False, False]


def test_a_block_wraps_round_a_ring_whose_count_it_does_not_divide():
    # 12 closed strips in a closed family; strips 10, 11, 0 .. 5 are 1 wide (a thin part all
    # round): pairs of them make 2, fours 4, so only the block of eight 10 .. 5 (past the last
    # line) leaves none under 3. The Kitten's 48 v lines round its tail needed a block of 32.
    w = np.full((3, 12), 5.0)
    w[1, [10, 11, 0, 1, 2, 3, 4, 5]] = 1.0
    plan = plan_merges(w, 3.0, np.full(3, 2), True, True, levels=2)
    assert plan["still_narrow"] == 0
    assert [(size, k0, active.tolist()) for size, k0, active in plan["blocks"] if size == 8] == \
        [(8, 10, [False, True, False])]


def test_the_rescue_level_takes_only_cells_under_the_paper_floor():
    # Evening at 5 with the paper's floor at 3, blocks of four and one level of rescue: column 1
    # has strips 0 .. 7 of 1 (pairs 2, under the floor), column 3 strips 8 .. 15 of 2 (pairs 4:
    # over the floor, under the evening threshold). Only column 1 takes a block of eight; a
    # second full level would take column 3 as well.
    w = np.full((4, 16), 6.0)
    w[1, 0:8] = 1.0
    w[3, 8:16] = 2.0

    def eights(plan):
        return [(k0, active.tolist()) for size, k0, active in plan["blocks"] if size == 8]

    plan = plan_merges(w, 5.0, np.full(4, 3), False, False, levels=1, floor=3.0)
    assert eights(plan) == [(0, [False, True, False, False])] and plan["still_narrow"] == 0
    plain = plan_merges(w, 5.0, np.full(4, 3), False, False, levels=1, floor=3.0, rescue=False)
    assert eights(plain) == [] and plain["still_narrow"] == 4
    full = plan_merges(w, 5.0, np.full(4, 3), False, False, levels=2, floor=3.0, rescue=False)
    assert eights(full) == [(0, [False, True, False, False]), (8, [False, False, False, True])]


def test_blocks_that_grow_for_one_block_and_give_way_to_another_still_meet_whole():
    # One h block (rows 0 .. 3) against two nested v blocks: the four (columns 4 .. 7) may not
    # grow over the h block's rows and leaves narrow cells if it gives way, so the h block gives
    # up its columns; the eight round it (columns 0 .. 7) grows both, the h block over those
    # columns again: each sweep undoes the last. However it ends, every h block and v block meet
    # in whole blocks or not at all.
    nv = nh = 8
    act = np.zeros(nv, bool)
    act[:6] = True
    blocks_h = [(4, 0, act)]
    four, eight = np.zeros(nh, bool), np.zeros(nh, bool)
    four[[0, 4, 5, 6, 7]] = True
    eight[[0, 1]] = True
    blocks_v = [(4, 4, four), (8, 0, eight)]

    def may_widen(fam, size, k0, cols, floor=False):
        return np.full(len(cols), not (fam == "v" and size == 4))

    def exposes(fam, size, k0, cols):
        return int(fam == "v") * len(cols)

    gh, gv = square_blocks(blocks_h, blocks_v, nv, nh, False, False, may_widen, exposes)
    assert act.tolist() == [True] * 6 + [False] * 2  # the input is not changed
    for size, k0, a_h in gh:
        rows = np.arange(k0, k0 + size)
        for size_v, j0, a_v in gv:
            cols = np.arange(j0, j0 + size_v)
            on_h, on_v = a_h[cols].sum(), a_v[rows].sum()
            assert (on_h == 0 or on_v == 0) or (on_h == len(cols) and on_v == len(rows))


@pytest.fixture(scope="module")
def dumbbell_strips():
    V, F = dumbbell()
    cmap, _ = scaled_to_size(conformal_map(V, F), 200.0)
    return build_strips(cmap, 24, 24, min_width=3.0), build_strips(cmap, 24, 24)


def test_a_merge_is_woven_consistently(dumbbell_strips):
    ss, _ = dumbbell_strips
    mw = ss.report["min_width"]
    assert mw["v"]["junctions"] > 0  # the neck and the poles crowd the meridians
    # Over and under alternate along every strip, through the junctions too.
    for s in ss.strips:
        over = [c["over"] for c in s.crossings]
        assert all(a != b for a, b in zip(over, over[1:])), s.id
        if s.closed and len(over) > 1:
            assert over[0] != over[-1], s.id
    assert ss.report["weave"]["conflicts"] == 0
    # Every crossing on both partners, once, on opposite sides; every join label on two ends.
    assert_crossings_paired(ss)
    labels = [j["label"] for s in ss.strips for j in s.joins]
    assert labels and all(labels.count(x) == 2 for x in labels)
    tips = [x for x in labels if ".T" in x]
    assert len(tips) >= 2 * mw["v"]["junctions"]
    # Strips that end at a junction end in a tip: their end rung has no width.
    for s in ss.strips:
        for j in s.joins:
            if ".T" in j["label"]:
                a, b = np.array(j["across"])
                assert np.linalg.norm(a - b) < 1e-9


def test_the_minimum_width_widens_the_dumbbell_meridians(dumbbell_strips):
    ss, plain = dumbbell_strips

    def p5(s_set, fam):
        r = []
        for s in s_set.strips:
            if s.family == fam:
                q = s.quads2d
                x = np.linalg.norm(q[:, 3] - q[:, 0], axis=1)
                r.append(x if s.closed else x[1:])
        return float(np.percentile(np.concatenate(r), 5))

    # Plain: 0.85 mm at the 5th percentile (0.28 when the sub-quads were even in the conformal
    # coordinate, most of them crowded into the poles); with the minimum width, at least 3 mm.
    assert p5(plain, "v") < 1.0 and p5(ss, "v") >= 3.0
    # Coverage and the distance to the surface hold.
    for f in "hv":
        assert 0.97 <= ss.report["coverage"][f] <= 1.03
    assert ss.report["distance_to_mesh_mm"]["max_rel_diagonal"] <= 0.015


def test_a_negative_minimum_width_is_refused():
    with pytest.raises(InputError, match="--min-width"):
        strip_options(24, 24, None, 200.0, -1.0)
    assert strip_options(24, 24, None, 200.0, 0.0)["strips"] == 24


def test_a_rung_with_no_width_between_two_quads_ends_one_piece_and_starts_the_next():
    # Three strips along 6 rungs (open): strip 1 collapses at rung 3 only (two runs of blocks
    # meeting there), so it is two pieces meeting tip to tip, not one piece pinched to a point.
    lo = np.array([[0] * 6, [1, 1, 1, 2, 1, 1], [2] * 6])
    hi = lo + 1
    hi[1, 3] = 2
    segs = strip_segments(lo, hi, False)
    assert segs[1] == [(0, 3, False), (3, 5, False)]
    assert segs[0] == [(0, 5, False)]
    # Closed along: a closed strip pinched at one rung opens there into one open piece.
    segs = strip_segments(lo, hi, True)
    assert segs[1] == [(3, 9, False)]


def test_even_plan_meets_the_spread_target_where_the_minimum_alone_does_not():
    from geometry.strips.widths import even_plan, rung_widths
    # 16 closed strips side by side on a flat grid (6 columns, one sub-quad each): strips 0-3 are
    # 1.5 wide, the rest 9. The minimum width (1) leaves them (spread 6); even widths at 3
    # regroup the narrow four into two of 3.
    widths = np.array([1.5] * 4 + [9.0] * 12)
    lines = np.concatenate([[0.0], np.cumsum(widths)])  # 17 lines: the family is bounded across
    A = 6
    P = np.zeros((A, 17, 3))
    P[:, :, 0] = lines[None, :]
    P[:, :, 1] = np.arange(A)[:, None]
    w = np.tile(widths, (A, 1))
    m = np.ones(A, np.int64)
    off = np.arange(A + 1)
    alone = even_plan(P, off, w, m, 1.0, True, False, target=None)
    assert alone["blocks"] == [] and alone["spread"] > 5
    even = even_plan(P, off, w, m, 1.0, True, False, target=3.0)
    assert even["spread"] <= 3.0 and even["blocks"]
    col = np.repeat(np.arange(A), m)
    lo, hi = strip_lines(even["blocks"], 16, col, True, False)
    r = rung_widths(P, lo, hi, True)
    assert r.min() >= 3.0 - 1e-9  # the four narrow strips became two of 3


def test_for_paper_the_map_turns_quasi_conformal_only_where_the_leaves_need_it():
    # A flat annulus: every circle as wide all round (variation 1.0), its rays 1.5 from the inner
    # to the outer edge, under the square root of the spread target: it stays conformal, and its
    # circles stay even (spread 1.01; the quasi-conformal map would tilt them to 1.9).
    from geometry.strips.widths import width_figures
    from tests.geometry.meshes import flat_annulus
    V, F = flat_annulus(n_vertices=4000, rng=np.random.default_rng(0))
    cmap, _ = scaled_to_size(conformal_map(V, F), 200.0)
    ss = build_strips(cmap, 24, 24, min_width=3.0)
    why = ss.report["quasi_conformal"]["default"]
    assert why["chosen_deg"] == 0.0 and max(why["along_leaf_variation_p90"].values()) < why["threshold"]
    assert why["along_leaf_variation_p90"]["h"] == pytest.approx(1.0, abs=0.05)
    assert width_figures(ss.strips)["h"]["spread"] < 1.05
    # The dumbbell's meridians run from the bulbs into the neck: 15 degrees.
    V, F = dumbbell()
    cmap, _ = scaled_to_size(conformal_map(V, F), 200.0)
    ss = build_strips(cmap, 24, 24, min_width=3.0)
    assert ss.report["quasi_conformal"]["default"]["chosen_deg"] == 15.0
    assert ss.report["quasi_conformal"]["max_angle_deg"] == 15.0
