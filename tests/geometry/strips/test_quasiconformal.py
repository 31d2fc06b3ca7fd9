"""The area-evening quasi-conformal option (geometry.strips.quasiconformal) against analytic truths."""
from __future__ import annotations

import numpy as np

from geometry.conformal import conformal_map
from geometry.strips.quasiconformal import crossing_angles, even_area_coordinates
from geometry.strips import build_strips
from geometry.strips.frame import st_coordinates, strip_frame
from tests.geometry.meshes import flat_rectangle, torus


def test_conformal_coordinates_cross_at_right_angles():
    V, F, corners = flat_rectangle(2.0, 1.0, n_vertices=1500)
    cmap = conformal_map(V, F, corners=corners)
    V, F = cmap.V, cmap.F
    frame = strip_frame(cmap)
    ang = crossing_angles(V, F, st_coordinates(cmap, frame))
    assert np.abs(ang - 90).max() < 1e-6
    # A shear s -> s + 0.3 t turns the leaves by atan(0.3) (the rectangle's s and t are lengths
    # up to one scale): 90 - 16.7 degrees.
    st = st_coordinates(cmap, frame)
    sheared = st.copy()
    scale = abs(frame.e1)
    sheared[:, :, 0] = st[:, :, 0] + 0.3 * st[:, :, 1] * abs(frame.e2) / scale
    assert np.allclose(crossing_angles(V, F, sheared), 90 - np.degrees(np.arctan(0.3)), atol=1e-6)


def test_on_a_torus_of_revolution_it_evens_a_family_without_turning_the_leaves():
    # The conformal factor of a torus of revolution depends on the meridian angle only: the
    # width of the family stacked along the meridian is the same function in every column, so
    # evening it per column turns no leaf (blend 1, angles unchanged) and makes its strips even.
    V, F = torus(3.0, 1.0, n_vertices=6000)
    cmap = conformal_map(V, F)
    plain = build_strips(cmap, 12, 12, equalize=False)
    qc = build_strips(cmap, 12, 12, equalize=False, quasi_conformal=15.0)
    info = qc.report["quasi_conformal"]
    assert info["blend"] == 1.0
    assert info["angle_deviation_deg"]["used"]["q"] < info["angle_deviation_deg"]["conformal"]["q"] + 1.0
    before = plain.report["rung_widths_mm"]
    after = qc.report["rung_widths_mm"]
    # The family stacked along the meridian: its strips differ in width (equalize=False), each
    # strip of even width along itself. The other family's strips vary along themselves
    # (R - r to R + r): no reparametrisation across them can change that.
    evened = min("hv", key=lambda f: after[f]["spread"])
    assert before[evened]["spread"] > 1.5 and after[evened]["spread"] < 1.02
    other = "v" if evened == "h" else "h"
    assert abs(after[other]["spread"] - before[other]["spread"]) < 0.02


def test_the_angle_bound_holds_where_evening_would_turn_the_leaves():
    # A bumpy torus: the width varies along the leaves too, evening it turns them; the blend
    # stops at the bound.
    V, F = torus(3.0, 1.0, n_vertices=6000)
    u = np.arctan2(V[:, 1], V[:, 0])
    V = V * (1 + 0.25 * np.cos(3 * u))[:, None]
    cmap = conformal_map(V, F)
    frame = strip_frame(cmap)
    st0 = st_coordinates(cmap, frame)
    st, info = even_area_coordinates(V, F, st0, frame, max_angle=10.0)
    assert 0.0 < info["blend"] < 1.0
    assert info["angle_deviation_deg"]["used"]["q"] <= 10.0 + 1e-6
    # Both coordinates keep their periods: every face's corners still differ by less than one turn.
    assert np.ptp(st[:, :, 0], axis=1).max() < 0.5 and np.ptp(st[:, :, 1], axis=1).max() < 0.5
