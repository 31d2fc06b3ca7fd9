"""Quad and annulus maps against analytic moduli, on irregular meshes of about 20,000 vertices."""
import numpy as np
import pytest

from geometry.conformal import auto_corners, conformal_map
from geometry.errors import InputError
from geometry.quality import conformality
from geometry.topology import boundary_loops
from tests.geometry import meshes

N = 20000


@pytest.mark.parametrize("build", [meshes.flat_rectangle, meshes.bent_rectangle])
def test_rectangle_modulus_and_conformality(build):
    V, F, corners = build(3.0, 1.0, n_vertices=N, rng=np.random.default_rng(1))
    cm = conformal_map(V, F, corners=corners)
    assert cm.case == "quad"
    assert cm.info["modulus"] == pytest.approx(3.0, rel=5e-3)
    lo, hi = cm.info["modulus_bounds"]
    assert lo <= cm.info["modulus"] <= hi
    # the image is the rectangle [0, 3] x [0, 1] with the corners at its corners
    first = {int(v): cm.uv[f, k] for (f, k), v in np.ndenumerate(cm.F)}
    z = np.array([first[int(c)] for c in cm.corners])
    np.testing.assert_allclose(z, [0, 3, 3 + 1j, 1j], atol=2e-2)
    q = conformality(cm.V, cm.F, cm.uv)
    assert q["qc_mean"] <= 1.02 and q["flipped"] == 0
    assert cm.info["residuals"]["harmonic"] < 1e-8


def test_corners_in_reverse_order_and_auto_corners():
    V, F, corners = meshes.flat_rectangle(2.0, 1.0, n_vertices=3000)
    cm = conformal_map(V, F, corners=corners[::-1])
    # clockwise (0,b), (a,b), (a,0), (0,0): |phi(c2)-phi(c1)| / |phi(c3)-phi(c2)| = a / b
    assert cm.info["modulus"] == pytest.approx(2.0, rel=1e-3)
    assert cm.info["corners_reversed"]
    cm = conformal_map(V, F, corners=corners[[1, 2, 3, 0]])  # starting at (a, 0): b / a
    assert cm.info["modulus"] == pytest.approx(0.5, rel=1e-3)
    assert not cm.info["corners_reversed"]
    auto = auto_corners(V, F)
    assert set(auto.tolist()) == set(corners.tolist())
    cm = conformal_map(V, F)
    assert cm.info["corners_auto"] and set(cm.corners.tolist()) == set(corners.tolist())
    assert cm.info["modulus"] in (pytest.approx(2.0, rel=1e-3), pytest.approx(0.5, rel=1e-3))


def test_bad_corners():
    V, F, corners = meshes.flat_rectangle(2.0, 1.0, n_vertices=500)
    loop = boundary_loops(F)[0]
    interior = np.setdiff1d(np.arange(len(V)), loop)[0]
    with pytest.raises(InputError, match="not on the boundary"):
        conformal_map(V, F, corners=[corners[0], corners[1], corners[2], interior])
    with pytest.raises(InputError, match="not in boundary order"):
        conformal_map(V, F, corners=corners[[0, 2, 1, 3]])
    with pytest.raises(InputError, match="four distinct"):
        conformal_map(V, F, corners=corners[[0, 1, 1, 3]])
    with pytest.raises(InputError, match="not vertices"):
        conformal_map(V, F, corners=[0, 1, 2, 10 ** 7])
    Vt, Ft = meshes.torus(n_vertices=300)
    with pytest.raises(InputError, match="disk"):
        conformal_map(Vt, Ft, corners=[0, 1, 2, 3])


def _cylinder_check(cm, modulus):
    assert cm.info["modulus"] == pytest.approx(modulus, rel=5e-3)
    # height 1 and period 1/modulus before scaling: the shorter is scaled to 1
    per = cm.periods[0]
    height = np.ptp(cm.uv.imag)
    assert abs(per) == pytest.approx(height / modulus, rel=5e-3)
    assert min(abs(per), height) == pytest.approx(1.0, rel=1e-9)
    # each boundary is a horizontal line (v constant)
    for loop in boundary_loops(cm.F):
        corner_v = cm.uv.imag[np.isin(cm.F, loop)]
        assert np.ptp(corner_v) < 1e-9
    # across the cut the two sides differ by the period
    q = conformality(cm.V, cm.F, cm.uv)
    assert q["qc_mean"] <= 1.02 and q["flipped"] == 0


def test_flat_annulus_modulus():
    V, F = meshes.flat_annulus(1.0, 3.0, n_vertices=N, rng=np.random.default_rng(2))
    cm = conformal_map(V, F)
    assert cm.case == "annulus"
    _cylinder_check(cm, np.log(3.0) / (2 * np.pi))


def test_cone_modulus():
    beta = np.pi / 5
    V, F = meshes.cone(1.0, 4.0, beta, n_vertices=N, rng=np.random.default_rng(3))
    cm = conformal_map(V, F)
    assert cm.case == "annulus"
    _cylinder_check(cm, np.log(4.0) / (2 * np.pi * np.sin(beta)))


def test_periods_are_the_jumps_across_the_cut():
    V, F = meshes.flat_annulus(1.0, 2.0, n_vertices=2000)
    cm = conformal_map(V, F)
    from geometry.cut_graph import mesh_edges
    me = mesh_edges(cm.F)
    inner = np.flatnonzero(~me.boundary)
    f0, f1 = me.EF[inner, 0], me.EF[inner, 1]
    v = me.E[inner, 0]
    z0 = cm.uv[f0, np.argmax(cm.F[f0] == v[:, None], 1)]
    z1 = cm.uv[f1, np.argmax(cm.F[f1] == v[:, None], 1)]
    jump = z1 - z0
    seam = np.abs(jump) > 1e-9
    assert seam.any()
    np.testing.assert_allclose(np.abs(jump[seam]), abs(cm.periods[0]), rtol=1e-9)
