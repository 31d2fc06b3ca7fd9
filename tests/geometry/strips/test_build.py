"""Strips on surfaces whose conformal maps are known in closed form."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from geometry.errors import InputError
from geometry.strips import build_strips
from tests.geometry.strip_maps import (bent_point, bent_rectangle_map, flat_annulus_map, torus_angles,
                                       torus_map)


def _rungs(q):
    return np.linalg.norm(q[:, 3] - q[:, 0], axis=1), np.linalg.norm(q[:, 2] - q[:, 1], axis=1)


def _check_crossings_agree(ss, tol):
    """Every crossing is on both partners, at the same 3D point, and at2d is that point of the quad."""
    by_id = {s.id: s for s in ss.strips}
    n = 0
    for s in ss.strips:
        q3, q2 = s.quads3d, s.quads2d
        w = np.concatenate(_rungs(q2)).mean()
        for i, c in enumerate(s.crossings):
            partner = by_id[c["with"]]
            back = [d for d in partner.crossings if d["with"] == s.id and d["cell"] == c["cell"]]
            assert len(back) == 1, f"{s.id} x {c['with']} is not on the partner"
            d = back[0]
            assert np.linalg.norm(np.subtract(c["at3d"], d["at3d"])) < tol * w
            assert c["over"] != d["over"]
            # at2d is the same point of the quad as at3d: equal distances to the four corners.
            d3 = np.linalg.norm(q3[i] - np.asarray(c["at3d"]), axis=1)
            d2 = np.linalg.norm(q2[i] - np.asarray(c["at2d"]), axis=1)
            assert np.abs(d3 - d2).max() < tol * w
            n += 1
    assert n == 2 * ss.report["crossings"]


def test_bent_rectangle_flattens_to_exact_rectangles_of_equal_width():
    a, b = 2.0, 1.0
    cmap, radius = bent_rectangle_map(a, b, nu=80, nv=40)
    n_h, n_v = 12, 16
    ss = build_strips(cmap, n_h, n_v)
    rep = ss.report
    assert (rep["h"], rep["v"]) == (n_h, n_v)
    assert not rep["closed"]["h"] and not rep["closed"]["v"]
    # Crossings lie where the flat grid points land on the cylinder (the analytic truth).
    x = np.linspace(0, a, n_v + 1)
    y = np.linspace(0, b, n_h + 1)
    X, Y = np.meshgrid(x, y, indexing="ij")
    truth = bent_point(X, Y, a, radius)
    got = ss.crossings.points[ss.crossings.pid]
    assert np.abs(got - truth).max() < 2e-3 * b / n_h * 10
    chord = 2 * radius * np.sin(a / n_v / radius / 2)
    for s in ss.strips:
        q2 = s.quads2d
        r0, r1 = _rungs(q2)
        w = b / n_h if s.family == "h" else chord
        step = chord if s.family == "h" else b / n_h
        assert np.allclose(r0, w, rtol=1e-3) and np.allclose(r1, w, rtol=1e-3)
        # A rectangle: both long sides straight and parallel, rungs perpendicular.
        side_a = np.concatenate([q2[:1, 0], q2[:, 1]])
        side_b = np.concatenate([q2[:1, 3], q2[:, 2]])
        d = side_a[-1] - side_a[0]
        d /= np.linalg.norm(d)
        nrm = np.array([-d[1], d[0]])
        # (The crossings lie on the polyhedral mesh, a chord sagitta inside the cylinder: the sides
        # are straight to 0.1% of the strip's length and 0.3% of its width.)
        length = np.linalg.norm(side_a[-1] - side_a[0])
        tol = min(1e-3 * length, 3e-3 * w)
        assert np.abs((side_a - side_a[0]) @ nrm).max() < tol
        assert np.abs((side_b - side_a[0]) @ nrm - w).max() < tol
        along = np.linalg.norm(q2[:, 1] - q2[:, 0], axis=1)
        assert np.allclose(along, step, rtol=1e-3)
        assert s.joins == [] and not s.closed
    assert rep["flatten_error_max"] < 1e-3
    assert 0.97 <= rep["coverage"]["h"] <= 1.03 and 0.97 <= rep["coverage"]["v"] <= 1.03
    assert rep["width_spread"]["h"]["placed"] < 1.001 and rep["width_spread"]["v"]["placed"] < 1.001
    _check_crossings_agree(ss, 0.01)


def test_torus_of_revolution_gives_closed_loops_with_even_widths():
    R, r = 3.0, 1.0
    cmap = torus_map(R, r, nu=160, nv=48)
    n_h = 24
    ss = build_strips(cmap, n_h)  # v count: the same mean width as the h strips
    rep = ss.report
    n_v = rep["v"]
    assert 60 <= n_v <= 84  # 2 pi R / (2 pi r / 24) = 72
    assert rep["closed"] == {"h": True, "v": True}
    assert all(s.closed for s in ss.strips)
    assert len(ss.strips) == n_h + n_v  # nothing split: the flattened loops do not overlap
    assert rep["crossings"] == n_h * n_v
    for s in ss.strips:
        assert [j["end"] for j in s.joins] == ["start", "end"]
        assert s.joins[0]["label"] == s.joins[1]["label"] == f"{s.id}.J0"
        # The closed loop's last rung is its first rung in 3D.
        assert np.allclose(s.quads3d[-1][[1, 2]], s.quads3d[0][[0, 3]])
    # Both families' quads have their corners at the same crossing points.
    P = ss.crossings.points
    for s in ss.strips:
        corners = s.quads3d[:, [0, 3]].reshape(-1, 3)
        d = np.linalg.norm(corners[:, None] - P[None], axis=2).min(axis=1)
        shared = d < 1e-12
        assert shared.sum() >= 2 * len(s.cells)
    assert rep["flatten_error_max"] < 1e-3
    assert 0.97 <= rep["coverage"]["h"] <= 1.03
    assert rep["weave"]["conflicts"] == 0
    _check_crossings_agree(ss, 0.01)
    # h strips lie between parallels; equal physical widths mean equally spaced tube angles phi.
    theta, phi = torus_angles(ss.crossings.points[ss.crossings.pid[0]], R)
    dphi = np.diff(np.unwrap(np.sort(np.mod(phi, 2 * np.pi))))
    dphi = np.append(dphi, 2 * np.pi - dphi.sum())
    assert np.allclose(dphi, 2 * np.pi / n_h, rtol=0.02)
    # Evenly spaced conformal levels would give widths in the ratio (R + r) / (R - r) = 2.
    assert 1.8 < rep["width_spread"]["h"]["conformal_steps"] < 2.05
    assert rep["width_spread"]["h"]["placed"] < 1.02
    assert rep["strip_width_spread"]["h"] < 1.02
    # v strips follow meridians at equal angles theta.
    th, _ = torus_angles(ss.crossings.points[ss.crossings.pid[:, 0]], R)
    dth = np.diff(np.unwrap(th))
    assert np.allclose(np.abs(dth), 2 * np.pi / n_v, rtol=0.01)


def test_flat_annulus_circles_close_and_rays_end_at_the_boundaries():
    r, R = 1.0, 3.0
    cmap = flat_annulus_map(r, R, nu=160, nv=30)
    n_rays = 36
    ss = build_strips(cmap, n_rays, 10)  # 36 rays (h: v = theta const), 10 rings
    rep = ss.report
    assert rep["closed"] == {"h": False, "v": True}
    rings = [s for s in ss.strips if s.closed]
    rays = [s for s in ss.strips if not s.closed]
    assert len(rays) == rep["h"] and all(s.joins == [] for s in rays)
    # A flat ring cut open closes up on itself in the plane, so each ring is split into pieces that
    # do not touch; the pieces hold the ring's cells in order and their joins link them in a loop.
    assert {s.index for s in rings} == set(range(rep["v"]))
    for j in range(rep["v"]):
        parts = [s for s in rings if s.index == j]
        assert len(parts) >= 2
        assert np.array_equal(np.concatenate([p.cells for p in parts]), ss.cells.shape[1] * j + np.arange(n_rays))
        ends = [(p.joins[0]["label"], p.joins[1]["label"]) for p in parts]
        assert ends[0][0] == ends[-1][1] == f"v{j}.J0"
        assert all(ends[i][1] == ends[i + 1][0] for i in range(len(parts) - 1))
        from shapely.geometry import Polygon
        assert all(Polygon(p.outline2d).is_valid for p in parts)
    # Rays run from the inner to the outer boundary.
    for s in rays:
        rho = np.linalg.norm(s.quads3d[:, :, :2], axis=2)
        assert abs(rho.min() - r) < 1e-3 and abs(rho.max() - R) < 1e-3
    # Equal widths: ring radii equally spaced between r and R (conformal steps would be geometric).
    rho = np.linalg.norm(ss.crossings.points[ss.crossings.pid[:, 0], :2], axis=1)
    rho = np.sort(rho)
    assert np.allclose(np.diff(rho), (R - r) / rep["v"], rtol=0.02)
    assert rep["width_spread"]["v"]["conformal_steps"] > 2.5
    assert rep["width_spread"]["v"]["placed"] < 1.02
    assert 0.97 <= rep["coverage"]["v"] <= 1.03
    _check_crossings_agree(ss, 0.01)


def test_uniform_conformal_levels_without_equalizing():
    cmap = flat_annulus_map(1.0, 3.0, nu=90, nv=24)
    ss = build_strips(cmap, 8, 6, equalize=False)
    rho = np.sort(np.linalg.norm(ss.crossings.points[ss.crossings.pid[:, 0], :2], axis=1))
    ratio = rho[1:] / rho[:-1]
    assert np.allclose(ratio, 3.0 ** (1 / 6), rtol=1e-3)  # log-spaced: equal steps of ln(rho)


def test_counts_from_a_width_and_evenness_for_closed_loops():
    cmap, _ = bent_rectangle_map(2.0, 1.0, nu=40, nv=20)
    V = cmap.V * 100.0  # a 200 mm x 100 mm sheet
    ss = build_strips(dataclasses.replace(cmap, V=V), width=10.0)
    assert ss.report["h"] == 10 and ss.report["v"] == 20
    assert abs(ss.report["width_mm"]["mean"] - 10.0) < 0.2
    ss = build_strips(dataclasses.replace(cmap, V=V), 5)  # v count: the same mean width as h
    assert ss.report["v"] == 10
    tor = torus_map(nu=60, nv=24)
    ss = build_strips(tor, width=2 * np.pi * 1.0 / 7)  # about 7 strips around the tube: made even
    assert ss.report["h"] % 2 == 0 and ss.report["v"] % 2 == 0
    with pytest.raises(InputError):
        build_strips(tor)
    with pytest.raises(InputError):
        build_strips(tor, 0)
    with pytest.raises(InputError, match="at least 3"):
        build_strips(tor, 2, 8)  # two strips around the tube would be chords across it
    assert build_strips(cmap, 1, 1).report["coverage"]["h"] > 0.97  # one open strip is fine


def test_mirrored_map_gives_the_same_counter_clockwise_strips():
    cmap, _ = bent_rectangle_map(2.0, 1.0, nu=40, nv=20)
    mirrored = dataclasses.replace(cmap, uv=np.conj(cmap.uv))
    a = build_strips(cmap, 6, 8)
    b = build_strips(mirrored, 6, 8)
    for ss in (a, b):
        for s in ss.strips:
            o = s.outline2d
            x, y = o[:, 0], o[:, 1]
            assert np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
            assert not np.allclose(o[0], o[-1])
    assert abs(a.report["coverage"]["h"] - b.report["coverage"]["h"]) < 1e-9


def test_periods_that_do_not_generate_the_cut_translations_are_refused_clearly():
    cmap = torus_map(nu=30, nv=12)
    g2 = dataclasses.replace(cmap, case="higher_genus", periods=np.array([1, 1j, 0.5 + 2j, 3.1 + 0.2j]))
    with pytest.raises(InputError, match="integer combinations of the periods"):
        build_strips(g2, 6, 6)


def test_odd_counts_on_a_torus_report_odd_cycles_at_the_seam():
    ss = build_strips(torus_map(nu=60, nv=24), 6, 5)
    w = ss.report["weave"]
    # Each of the 6 closed h loops crosses 5 v strips: no alternation closes around it.
    assert sorted(w["odd_cycles"]) == sorted(f"h{k}" for k in range(6))
    assert w["conflicts"] == 6
    for s in ss.strips:
        seq = [c["over"] for c in s.crossings]
        inner = sum(x == y for x, y in zip(seq[:-1], seq[1:]))
        assert inner == 0  # the floats are at the seams, never inside a strip


def test_crossings_outside_a_ragged_boundary_are_snapped_onto_it():
    # The discrete map of a disk reaches the rectangle's sides only roughly: pull the image of the
    # top side 0.2% inside, so the top cut line's crossings fall just outside the image.
    cmap, radius = bent_rectangle_map(2.0, 1.0, nu=40, nv=20)
    F = cmap.F
    top = np.isclose(cmap.V[F][:, :, 1], 1.0)
    inner = ~np.isin(F, cmap.corners)
    uv = np.where(top & inner, cmap.uv - 2e-3j, cmap.uv)
    ss = build_strips(dataclasses.replace(cmap, uv=uv), 10, 16)
    assert ss.crossings.snapped.sum() >= 15  # the top row (the corners stay where they are)
    top_row = ss.crossings.points[ss.crossings.pid[:, -1]]
    assert np.allclose(top_row[:, 1], 1.0, atol=1e-9)  # snapped onto the top boundary of the mesh
    truth = bent_point(np.linspace(0, 2.0, 17), np.ones(17), 2.0, radius)
    assert np.abs(top_row - truth).max() < 0.02  # near where the top crossings belong
    assert 0.97 <= ss.report["coverage"]["h"] <= 1.03
    _check_crossings_agree(ss, 0.01)


def test_uniform_bend_keeps_even_widths_and_reports_the_strips_it_needs():
    # The rectangle bent around a cylinder of radius 0.4 (5 rad): the curvature across the v strips
    # is the same everywhere, so the sag limit narrows none of them more than another.
    cmap, radius = bent_rectangle_map(2.0, 1.0, nu=120, nv=30, radius=0.4)
    diag = float(np.linalg.norm(np.ptp(cmap.V, axis=0)))
    rep = build_strips(cmap, 4, 6, sag=0.01).report
    assert rep["width_spread"]["v"]["placed"] < 1.01 and rep["width_spread"]["h"]["placed"] < 1.01
    lim = rep["sag_limit"]
    # w^2 / (8 r) <= 0.01 diag over the 2 units around the bend: 2 / sqrt(8 r 0.01 diag) strips.
    expected = 2 / np.sqrt(8 * radius * 0.01 * diag)
    assert expected <= lim["v"]["strips_needed"] <= 1.25 * expected
    assert lim["h"]["strips_needed"] < 0.3 * lim["v"]["strips_needed"]
