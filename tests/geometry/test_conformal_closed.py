"""Closed surfaces: the flat torus (tau), higher genus (2g - 2 zeros), the punctured sphere."""
import numpy as np
import pytest

from geometry.conformal import auto_punctures, conformal_map
from geometry.cut_graph import mesh_edges
from geometry.errors import InputError
from geometry.quality import conformality
from geometry.topology import boundary_loops, mesh_topology
from tests.geometry import meshes


def _jumps(cm):
    me = mesh_edges(cm.F)
    inner = np.flatnonzero(~me.boundary)
    f0, f1 = me.EF[inner, 0], me.EF[inner, 1]
    v = me.E[inner, 0]
    z0 = cm.uv[f0, np.argmax(cm.F[f0] == v[:, None], 1)]
    z1 = cm.uv[f1, np.argmax(cm.F[f1] == v[:, None], 1)]
    return z1 - z0


@pytest.mark.parametrize("R, r", [(3.0, 1.0), (1.6, 1.0)])
def test_torus_of_revolution_tau(R, r):
    V, F = meshes.torus(R, r, n_vertices=20000, rng=np.random.default_rng(4))
    cm = conformal_map(V, F)
    assert cm.case == "torus"
    tau = complex(*cm.info["tau"])
    truth = meshes.torus_tau(R, r)
    assert abs(tau - truth) / abs(truth) < 5e-3
    assert abs(tau.real) <= 0.5 + 1e-12 and abs(tau) >= 1 - 1e-12
    np.testing.assert_allclose(cm.periods, [1, tau])
    # every jump across the cut is an integer combination of the periods 1 and tau
    jump = _jumps(cm)
    b = np.round(jump.imag / tau.imag)
    a = np.round(jump.real - b * tau.real)
    np.testing.assert_allclose(jump, a + b * tau, atol=1e-8)
    assert conformality(cm.V, cm.F, cm.uv)["qc_mean"] <= 1.02
    assert cm.zero_multiplicities.sum() == 0


@pytest.mark.parametrize("holes, genus", [
    (((12, 27, 8, 22), (33, 48, 8, 22)), 2),
    (((6, 16, 8, 22), (24, 36, 8, 22), (44, 54, 8, 22)), 3),
])
def test_higher_genus_zeros(holes, genus):
    V, F = meshes.double_plate(nx=60, ny=30, holes=holes)
    assert mesh_topology(V, F)["genus"] == genus
    cm = conformal_map(V, F)
    assert cm.case == "higher_genus"
    assert int(cm.zero_multiplicities.sum()) == 2 * genus - 2
    assert len(cm.periods) == 2 * genus
    assert min(abs(cm.periods)) == pytest.approx(1.0)
    assert cm.info["residuals"]["closed"] < 1e-10 and cm.info["residuals"]["harmonic"] < 1e-10
    # the map is locally conformal away from the zeros
    q = conformality(cm.V, cm.F, cm.uv)
    assert q["qc_median"] < 1.1


def test_sphere_is_punctured_far_apart():
    V, F = meshes.icosphere(4)
    p = auto_punctures(V, F)
    assert V[p[0]] @ V[p[1]] < -0.95  # nearly antipodal
    cm = conformal_map(V, F)
    assert cm.case == "sphere"
    t = mesh_topology(cm.V, cm.F)
    assert (t["genus"], t["boundaries"]) == (0, 2)
    assert cm.info["punctures_auto"] and sorted(cm.info["punctures"].tolist()) == sorted(p.tolist())
    # two antipodal caps of angular radius a: annulus of modulus 2 ln(cot(a/2)) / (2 pi)
    loops = boundary_loops(cm.F)
    a = np.mean([np.arccos(np.clip(np.abs(cm.V[lp] @ (cm.V[lp].mean(0) / np.linalg.norm(cm.V[lp].mean(0)))), -1, 1)).mean()
                 for lp in loops])
    assert cm.info["modulus"] == pytest.approx(2 * np.log(1 / np.tan(a / 2)) / (2 * np.pi), rel=0.05)
    assert conformality(cm.V, cm.F, cm.uv)["qc_median"] < 1.05


def test_sphere_punctures_given_and_bad():
    V, F = meshes.icosphere(3)
    cm = conformal_map(V, F, punctures=[0, 3])
    assert not cm.info["punctures_auto"]
    with pytest.raises(InputError, match="too close"):
        conformal_map(V, F, punctures=[0, int(F[F[:, 0] == 0][0, 1])])
    with pytest.raises(InputError, match="closed genus-0"):
        conformal_map(*meshes.torus(n_vertices=300), punctures=[0, 5])


def test_chosen_form_is_the_most_uniform():
    from geometry.cut_graph import closed_form_basis, tree_cotree
    from geometry.harmonic import harmonic_forms, mesh_operators
    from geometry.holomorphic import choose_form, conjugate_matrix, form_geometry, uniformity

    V, F = meshes.double_plate()
    me = mesh_edges(F)
    tc = tree_cotree(V, F, me)
    Om = harmonic_forms(mesh_operators(V, F, me), closed_form_basis(F, me, tc), pin=tc.root)
    fg = form_geometry(V, F, me, Om)
    Lam = conjugate_matrix(fg)
    # the conjugate of the conjugate is minus the form
    np.testing.assert_allclose(Lam @ Lam, -np.eye(len(Lam)), atol=0.05)
    x, score = choose_form(fg, Lam)

    def score_of(y):
        g, gs = fg.G @ y, fg.G @ (Lam @ y)
        return uniformity(np.sum(g * g, 1) + np.sum(gs * gs, 1), fg.area)

    assert score == pytest.approx(score_of(x), rel=1e-6)
    rng = np.random.default_rng(1)
    others = list(np.eye(len(x))) + list(rng.standard_normal((20, len(x))))
    assert all(score <= score_of(y) + 1e-9 for y in others)
