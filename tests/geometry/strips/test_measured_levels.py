"""Cut lines placed by measured sag: the sagitta of a circle, the minimax cover of a circle and of a bump."""
from __future__ import annotations

import numpy as np
import pytest


def _circle(r, N, m=1):
    a = 2 * np.pi * np.arange(N) / N
    P = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(N)], axis=1)
    return np.repeat(P[None], m, axis=0)


def test_chord_sag_table_is_the_sagitta_of_a_circle():
    from geometry.strips.measured_levels import chord_sag_table, sag_reach
    r, N = 2.0, 96
    lengths = np.array([1, 2, 4, 8, 16, 24, 48])
    table = chord_sag_table(_circle(r, N), True, lengths)
    # The midpoint of an even-length arc is sampled: the sag is the sagitta r (1 - cos(theta / 2)).
    truth = r * (1 - np.cos(np.pi * lengths / N))
    assert np.all(table[0] == 0)  # one step: no point between the rung's ends
    assert np.allclose(table[1:], truth[1:, None], rtol=1e-5, atol=1e-6)
    # Bounded: strips that would pass the end are cut at it.
    tb = chord_sag_table(_circle(r, N)[:, : N // 2 + 1], False, lengths)
    assert tb[-1, 0] == pytest.approx(r, rel=1e-5)  # the whole half circle: its sagitta is r
    reach = sag_reach(table, lengths, r * (1 - np.cos(np.pi * 6 / N)))
    assert np.allclose(reach, 6.0, atol=0.3)  # between the listed lengths, by the sag


def test_minimax_levels_even_on_a_circle_and_narrow_over_a_bump():
    from geometry.strips.measured_levels import chord_sag_table, minimax_levels
    r, N, n = 1.0, 240, 12
    lengths = np.unique(np.rint(np.geomspace(1, N // 2, 20)).astype(np.int64))
    table = chord_sag_table(_circle(r, N), True, lengths)
    knots = np.linspace(0.0, 1.0, N + 1)
    cum = knots * 2 * np.pi * r
    best = r * (1 - np.cos(np.pi / n))  # n equal arcs
    levels, info = minimax_levels(table, lengths, knots, cum, n, True, 0.5 * best)
    assert len(levels) == n and info["strips_needed"] > n
    assert info["tolerance_used"] == pytest.approx(best, rel=0.05)  # the minimax: equal arcs
    gaps = np.diff(np.append(levels, levels[0] + 1.0))
    assert np.allclose(gaps, 1.0 / n, rtol=0.05)
    # A straight profile with one smooth bump (0.1 high, between x = 0.4 and 0.6): within a
    # tolerance the count can keep, the strips over the bump are narrowed and the others keep
    # about even widths.
    x = np.linspace(0.0, 1.0, N + 1)
    y = np.where(np.abs(x - 0.5) < 0.1, 0.05 * (1 + np.cos(np.pi * (x - 0.5) / 0.1)), 0.0)
    P = np.stack([x, y, np.zeros_like(x)], axis=1)[None]
    lengths = np.unique(np.rint(np.geomspace(1, N, 24)).astype(np.int64))
    table = chord_sag_table(P, False, lengths)
    tol = 0.004
    levels, info = minimax_levels(table, lengths, x, x.copy(), 10, False, tol)
    assert len(levels) == 11 and levels[0] == 0.0 and levels[-1] == 1.0
    assert info["tolerance_used"] == tol and 10 >= info["strips_needed"] > 2
    w = np.diff(levels)
    mid = 0.5 * (levels[:-1] + levels[1:])
    over = np.abs(mid - 0.5) < 0.1
    assert w[over].max() < 0.6 * w[~over].min()
    away = w[np.abs(mid - 0.5) > 0.2]
    assert away.max() / away.min() < 1.3  # about even away from the bump
    # Every strip's sag within the tolerance (measured on the profile itself).
    for a, b in zip(levels[:-1], levels[1:]):
        inside = (x >= a) & (x <= b)
        A, B = P[0][np.argmin(np.abs(x - a))], P[0][np.argmin(np.abs(x - b))]
        d = B - A
        rr = P[0][inside] - A
        dist = np.linalg.norm(rr - np.outer(rr @ d / (d @ d), d), axis=1)
        assert dist.max() <= tol * 1.15  # grid resolution: 1/240 of the range


def test_strip_sags_are_the_sagitta_of_a_cylinder():
    # The rectangle bent half a turn onto a cylinder of radius r: a strip across the bend (s) from
    # x0 to x1 stands r (1 - cos((x1 - x0) / (2 r))) off it; along the axis (t) it is straight.
    from geometry.strips.frame import st_coordinates, strip_frame
    from geometry.strips.measured_levels import strip_sags
    from tests.geometry.strip_maps import bent_rectangle_map
    cmap, r = bent_rectangle_map(2.0, 1.0, nu=120, nv=30)
    frame = strip_frame(cmap)
    st = st_coordinates(cmap, frame)
    levels = np.array([0.0, 0.2, 0.7, 1.5, 2.0])
    sag = strip_sags(cmap.V, cmap.F, st, frame, 0, levels, [0, 1, 2, 3])
    assert np.allclose(sag, r * (1 - np.cos(np.diff(levels) / (2 * r))), rtol=0.02)
    # (the facets of the mesh stand about 5e-5 off the cylinder)
    assert strip_sags(cmap.V, cmap.F, st, frame, 1, np.array([0.0, 0.5, 1.0]), [0, 1]).max() < 1e-3 * r
