"""Where the cut lines go: the sag density on a cylinder and the capped density, in closed form."""
from __future__ import annotations

import numpy as np
import pytest

from tests.geometry.strip_maps import bent_rectangle_map


def test_sag_density_on_a_cylinder_needs_narrow_strips_only_across_the_bend():
    from geometry.strips.frame import st_coordinates, strip_frame
    from geometry.strips.levels import across_curvature, sag_density
    cmap, radius = bent_rectangle_map(2.0, 1.0, nu=80, nv=40)
    frame = strip_frame(cmap)
    st = st_coordinates(cmap, frame)
    tol = 1e-3
    # s runs around the bend (across the v strips), t along the cylinder's axis (across the h strips).
    k, grad = across_curvature(cmap.V, cmap.F, st, axis=0, smooth=0)
    # From vertex normals on this triangulation: within 10% (an overestimate, the safe side).
    assert np.median(k) == pytest.approx(1 / radius, rel=0.1)
    assert np.median(grad) == pytest.approx(1.0, rel=1e-3)
    edges, rho = sag_density(cmap.V, cmap.F, st, frame, 0, tol, bins=64)
    # A strip of width w on a cylinder of radius r stands w^2 / (8 r) off it: w <= sqrt(8 r tol).
    expected = 2.0 / np.sqrt(8 * radius * tol)
    assert expected <= float(np.sum(rho * np.diff(edges))) <= 1.25 * expected
    edges, rho = sag_density(cmap.V, cmap.F, st, frame, 1, tol, bins=64)
    assert float(np.sum(rho * np.diff(edges))) < 0.3 * expected  # straight across the h strips (vertex normals at the curved ends)


def test_capped_density_evens_widths_except_where_the_sag_decides():
    from geometry.strips.levels import capped_density
    edges = np.linspace(0.0, 1.0, 101)
    w = np.ones(100)
    rho = np.where(np.arange(100) < 10, 30.0, 0.0)
    d, needed, capped = capped_density(10, edges, w, rho)
    assert needed == pytest.approx(3.0) and capped == pytest.approx(0.1)
    assert np.allclose(d[:10], 30.0) and np.allclose(d[10:], 7.0 / 0.9, rtol=1e-6)
    assert float(np.sum(d * np.diff(edges))) == pytest.approx(10.0, rel=1e-6)
    # Two strips cannot meet the tolerance (three are needed): the sag need is scaled to 80% of
    # the count and the rest spread evenly.
    d, needed, capped = capped_density(2, edges, w, rho)
    assert needed == pytest.approx(3.0)
    assert np.allclose(d[:10], 30.0 * 1.6 / 3.0) and np.allclose(d[10:], 0.4 / 0.9, rtol=1e-6)


def test_greatest_width_leaves_out_a_crushed_face():
    # A scan's face crushed in the conformal image (the Bimba's ear holds a few) has an enormous
    # conformal factor and no length: the plain maximum takes it for the widest band, the maximum
    # that leaves out the widest thousandth of each leaf does not.
    from geometry.strips.frame import st_coordinates, strip_frame
    from geometry.strips.levels import width_density
    cmap, _ = bent_rectangle_map(2.0, 1.0, nu=80, nv=40)
    frame = strip_frame(cmap)
    st = st_coordinates(cmap, frame).copy()
    _, plain = width_density(cmap.V, cmap.F, st, frame, 0, 16, power=np.inf)
    f = len(st) // 2
    st[f] = st[f].mean(axis=0) + 1e-4 * (st[f] - st[f].mean(axis=0))  # its image shrunk 10**4 times
    _, crushed = width_density(cmap.V, cmap.F, st, frame, 0, 16, power=np.inf)
    _, robust = width_density(cmap.V, cmap.F, st, frame, 0, 16, power=np.inf, skip=1e-3)
    assert crushed.max() > 100 * plain.max()
    assert np.allclose(robust, plain, rtol=0.05)


def test_sub_levels_even_in_length_follow_the_density_in_closed_form():
    # A density e^(-4 t) on [0, 1] (a cell running into a puncture): the integral from a to x is
    # (e^(-4a) - e^(-4x)) / 4, so m steps of equal length end where that reaches k/m of the cell's.
    from geometry.strips.levels import refine_levels
    edges = np.linspace(0.0, 1.0, 4001)
    mid = 0.5 * (edges[1:] + edges[:-1])
    w = np.exp(-4 * mid)
    levels = np.array([0.0, 0.25, 1.0])
    sub, off = refine_levels(levels, np.array([1, 4]), False, edges, w)
    assert off.tolist() == [0, 1, 5] and sub[0] == 0.0 and sub[1] == 0.25 and sub[-1] == 1.0
    a, b = 0.25, 1.0
    k = np.arange(1, 4) / 4
    want = -np.log(np.exp(-4 * a) - k * (np.exp(-4 * a) - np.exp(-4 * b))) / 4
    assert sub[2:5] == pytest.approx(want, abs=1e-4)
    # Without a density the steps are even in the coordinate, as before.
    even, _ = refine_levels(levels, np.array([1, 4]), False)
    assert even[1:5] == pytest.approx([0.25, 0.4375, 0.625, 0.8125])
    # A closed family's last cell runs across the end of the period: steps stay within it.
    sub, off = refine_levels(np.array([0.0, 0.5]), np.array([2, 2]), True, edges, np.ones(4000))
    assert sub == pytest.approx([0.0, 0.25, 0.5, 0.75])
