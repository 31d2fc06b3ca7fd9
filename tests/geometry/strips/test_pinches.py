"""Pinched strips eased apart: on a flat family of lines, where the widths are known exactly."""
from __future__ import annotations

import numpy as np
import pytest

from geometry.strips.pinches import MOVE_SHARE, TAPER_RUNGS, pinch_offsets


def _flat_family(widths):
    """Lines across a plane: rung ``i`` at ``x = i``, line ``l`` at ``y = sum(widths[i, :l])``;
    the levels are the lines' ``y / 70`` where every strip is 7 wide (level gap 0.1)."""
    widths = np.asarray(widths, float)
    A, n = widths.shape
    y = np.concatenate([np.zeros((A, 1)), np.cumsum(widths, axis=1)], axis=1)  # (A, n + 1)
    P = np.stack([np.repeat(np.arange(A, dtype=float)[:, None], n + 1, axis=1), y, np.zeros_like(y)], axis=-1)
    levels = np.arange(n + 1) / 10.0
    lo = np.repeat(np.arange(n)[:, None], A, axis=1)
    return P, levels, lo, lo + 1


def test_a_pinched_strip_is_widened_to_the_target_by_its_neighbours():
    # Six open strips 7 wide along 30 rungs; strip 3 pinches to 2.2 over rungs 12 .. 14 (its upper
    # line comes down, so strip 4 is 11.8 there).
    w = np.full((30, 6), 7.0)
    w[12:15, 3] = 2.2
    w[12:15, 4] = 11.8
    P, levels, lo, hi = _flat_family(w)
    off = pinch_offsets(P, levels, lo, hi, False, False, 3.18)
    assert off.shape == (30, 7)
    # Only strip 3's two lines move: line 3 down, line 4 up; the boundary and the rest stay.
    assert np.flatnonzero(np.abs(off).sum(axis=0)).tolist() == [3, 4]
    # In the plane a level is 70 long where a strip is 7 wide (strip 2), 118 where 11.8 (strip 4).
    grown = -off[12:15, 3] * 70.0 + off[12:15, 4] * 118.0
    np.testing.assert_allclose(2.2 + grown, 3.18, atol=1e-9)
    np.testing.assert_allclose(-off[12:15, 3] * 70.0, 0.49, atol=1e-9)  # half the difference each
    # The offsets taper to nothing over TAPER_RUNGS rungs on either side of the pinch.
    assert np.all(off[:12 - TAPER_RUNGS] == 0) and np.all(off[15 + TAPER_RUNGS:] == 0)
    assert 0 < off[11, 4] < off[12, 4] and 0 < off[15, 4] < off[14, 4]


def _eased_widths(w, off, rung):
    """The flat family's strip widths at ``rung`` once its lines move by ``off`` (in levels, 0.1
    per strip): a line moving down goes into the strip below it, up into the one above."""
    w = np.asarray(w, float)[rung]
    y = np.concatenate([[0.0], np.cumsum(w)])
    o = off[rung]
    into = np.where(o < 0, np.arange(len(y)) - 1, np.arange(len(y))).clip(0, len(w) - 1)
    return np.diff(y + o * w[into] / 0.1)


def test_no_easing_at_a_tip_or_where_the_strips_beside_have_no_width_to_give():
    # Strip 2 tapers from nothing at rung 0 (its tip) and is 7 wide beyond; at rung 10 strip 4 is
    # pinched to 2 among strips of 3.3, which within reach could give 0.12 each, not 1.18.
    w = np.full((20, 8), 7.0)
    w[0:3, 2] = [0.5, 1.5, 2.5]
    w[10, 1:8] = 3.3
    w[10, 4] = 2.0
    P, levels, lo, hi = _flat_family(w)
    off = pinch_offsets(P, levels, lo, hi, False, False, 3.18)
    assert np.all(off == 0)


def test_the_width_comes_from_further_on_where_the_neighbours_have_too_little():
    # Strip 4 pinched to 2 between strips of 3.5 (0.32 to give each), strip 2 beyond 7 wide and
    # strip 5 beside the boundary: the below side gives 0.86 (0.32 from strip 3, 0.54 from strip
    # 2, line 3 moving on), the above side its 0.32; strip 0 pinched to 2.4 beside the boundary
    # takes all of its 0.78 from above.
    w = np.full((20, 6), 7.0)
    w[10, 3] = w[10, 5] = 3.5
    w[10, 4] = 2.0
    w[15, 0] = 2.4
    P, levels, lo, hi = _flat_family(w)
    off = pinch_offsets(P, levels, lo, hi, False, False, 3.18)
    np.testing.assert_allclose(_eased_widths(w, off, 10), [7.0, 7.0, 6.46, 3.18, 3.18, 3.18], atol=1e-9)
    np.testing.assert_allclose(_eased_widths(w, off, 15), [3.18, 6.22, 7.0, 7.0, 7.0, 7.0], atol=1e-9)
    assert np.all(off[:, [0, 6]] == 0)  # the boundary stays


def test_a_closed_family_eases_across_its_last_line():
    # Ten closed strips round a cylinder of circumference 70 along 12 rungs: strip 9 (from line 9
    # round to line 0) pinches to about 2.1 over rungs 5 .. 7, line 9 having moved towards line 0.
    R = 70.0 / (2 * np.pi)
    theta = np.repeat((2 * np.pi * np.arange(10) / 10)[None, :], 12, axis=0)
    theta[5:8, 9] = 2 * np.pi * 0.97
    P = np.stack([np.repeat(np.arange(12.0)[:, None], 10, axis=1), R * np.cos(theta), R * np.sin(theta)], axis=-1)
    levels = np.arange(10) / 10.0
    lo = np.repeat(np.arange(10)[:, None], 12, axis=1)
    hi = (lo + 1) % 10
    off = pinch_offsets(P, levels, lo, hi, True, True, 3.18)
    assert np.flatnonzero(np.abs(off).sum(axis=0)).tolist() == [0, 9]
    assert np.all(off[5:8, 9] < 0) and np.all(off[5:8, 0] > 0)  # line 9 down, line 0 up past the seam
    eased = theta.copy()
    # Strip 8's levels 0.8 .. 0.9 span the angles 0.8 .. 0.97 turns there, strip 0's 0 .. 0.1 turns.
    eased[:, 9] += 2 * np.pi * off[:, 9] * 1.7
    eased[:, 0] += 2 * np.pi * off[:, 0]
    chord = 2 * R * np.sin(0.5 * (eased[5:8, 0] + 2 * np.pi - eased[5:8, 9]))
    np.testing.assert_allclose(chord, 3.18, rtol=0.02)  # the conversion is by chords: to first order


def test_points_located_one_by_one_are_the_crossings_of_their_levels():
    # On a torus of revolution (both coordinates closed), points at arbitrary (s, t) are where
    # the s-level crosses the t-level: the grid locator finds the same points.
    from geometry.strips.crossings import locate_crossings, locate_points
    from geometry.strips.frame import st_coordinates, strip_frame
    from tests.geometry.strip_maps import torus_map

    cmap = torus_map(3.0, 1.0, nu=90, nv=36)
    frame = strip_frame(cmap)
    st = st_coordinates(cmap, frame)
    rng = np.random.default_rng(4)
    s, t = np.sort(rng.uniform(0, 1, 7)), np.sort(rng.uniform(0, 1, 5))
    grid = locate_crossings(cmap.V, cmap.F, st, frame, s, t)
    S, T = np.meshgrid(s, t, indexing="ij")
    pts, face, bary = locate_points(cmap.V, cmap.F, st, frame, S.ravel(), T.ravel())
    np.testing.assert_allclose(pts, grid.points[grid.pid].reshape(-1, 3), atol=1e-9)
    np.testing.assert_allclose(bary.sum(axis=1), 1.0)


def test_along_the_taper_no_strip_that_gives_width_goes_under_the_target():
    # Strip 3 pinched to 2 at rung 10 between strips of 7; a rung on, strip 2 is only 3.3 wide:
    # the taper would take more than its 0.12 there, so the move is scaled down to what it has.
    w = np.full((20, 6), 7.0)
    w[10, 3] = 2.0
    w[11, 2] = 3.3
    P, levels, lo, hi = _flat_family(w)
    off = pinch_offsets(P, levels, lo, hi, False, False, 3.18)
    np.testing.assert_allclose(_eased_widths(w, off, 10)[3], 3.18, atol=1e-9)
    for r in range(20):
        eased = _eased_widths(w, off, r)
        assert np.all(eased >= np.minimum(w[r], 3.18) - 1e-9), r
    assert _eased_widths(w, off, 11)[2] == pytest.approx(3.18)
