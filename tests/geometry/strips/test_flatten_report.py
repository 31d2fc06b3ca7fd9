"""The flattening report (geometry.strips.flatten_report) against analytic truths."""
from __future__ import annotations

import numpy as np
import pytest

from geometry.conformal import conformal_map
from geometry.strips.flatten_report import angle_defects, flattening_report
from geometry.strips import build_strips
from tests.geometry.meshes import bent_rectangle, icosphere, torus


def test_angle_defects_add_up_to_gauss_bonnet():
    V, F = icosphere(3)
    assert angle_defects(V, F).sum() == pytest.approx(4 * np.pi, abs=1e-9)  # chi = 2
    V, F = torus(3.0, 1.0, n_vertices=1500)
    assert abs(angle_defects(V, F).sum()) < 1e-9  # chi = 0


def test_a_developable_surface_needs_no_stretching_and_a_torus_does():
    # A rectangle bent onto a cylinder has no Gaussian curvature: paper takes it everywhere.
    V, F, corners = bent_rectangle(2.0, 1.0, n_vertices=3000)
    fl = build_strips(conformal_map(V, F, corners=corners), 8, 4).report["flattening"]
    assert fl["stretched_crossings"]["count"] == 0
    assert fl["stretched_crossings"]["strain_max"] < 1e-4  # the inscribed mesh is not quite developable
    assert fl["sides"]["within"] and fl["sides"]["max"] < 1e-5
    # A torus R = 3, r = 1: K = cos(v) / (r (R + r cos v)), 1/4 on the outer equator. A cell there
    # of 2 pi (R + r) / 12 by 2 pi r / 12 wide needs about K * short^2 / 12.
    V, F = torus(3.0, 1.0, n_vertices=6000)
    ss = build_strips(conformal_map(V, F), 12, 12, equalize=False)
    st = ss.report["flattening"]["stretched_crossings"]
    short = 2 * np.pi * 1.0 / 12
    expect = 0.25 * short ** 2 / 12
    assert 0.5 * expect < st["strain_max"] < 2.0 * expect
    assert st["count"] > 0


def test_sides_are_measured_as_written():
    class Piece:
        id = "h0"
        quad_cell = None

    p = Piece()
    # One quad with a 0.06 mm side: rounded to 4 decimals it is 0.08% off, to 6 it is exact.
    p.quads3d = np.array([[[0, 0, 0], [0.06004, 0, 0], [0.06004, 1, 0], [0, 1, 0]]], float)
    p.quads2d = p.quads3d[..., :2].copy()
    p.quads2d[0, 1, 0] = p.quads2d[0, 2, 0] = 0.06004 + 0.4e-4  # unrounded 0.067% longer
    p.diag02 = np.array([True])
    fl4 = flattening_report([p], decimals=4)
    assert fl4["sides"]["max"] == pytest.approx(abs(0.0601 - 0.0600) / 0.0600, rel=1e-6)
    fl6 = flattening_report([p], decimals=6)
    assert fl6["sides"]["max"] == pytest.approx(0.4e-4 / 0.06004, rel=1e-3)
    assert "stretched_crossings" not in fl6
