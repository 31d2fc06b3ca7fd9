"""Choosing the holomorphic form of a genus-2 surface for the most even strip widths."""
from __future__ import annotations


import numpy as np
import pytest

from geometry.conformal import conformal_map
from geometry.cut_graph import closed_form_basis, mesh_edges, tree_cotree
from geometry.form_choice import choose_even_form, complex_basis, log_modulus_spread
from geometry.harmonic import harmonic_forms, mesh_operators
from geometry.holomorphic import choose_form, conjugate_matrix, form_geometry
from geometry.topology import mesh_topology
from tests.geometry import meshes
from tests.shared_data import shared_mesh



def _eight():
    V, F, entry = shared_mesh("eight")
    assert entry["genus"] == 2 and entry["boundaries"] == 0
    return V, F


MESH = {"plate": meshes.double_plate, "eight": _eight}


def _basis(V, F):
    me = mesh_edges(F)
    tc = tree_cotree(V, F, me)
    Om = harmonic_forms(mesh_operators(V, F, me), closed_form_basis(F, me, tc), pin=tc.root)
    fg = form_geometry(V, F, me, Om)
    return fg, conjugate_matrix(fg)


def _p5_p95_log_modulus(fg, Lam, x):
    """Independent of the module: numpy's weighted percentiles of log|zeta| by face area."""
    g, gs = fg.G @ x, fg.G @ (Lam @ x)
    lm = 0.5 * np.log(np.sum(g * g, 1) + np.sum(gs * gs, 1))
    lo, hi = np.percentile(lm, [5, 95], weights=fg.area, method="inverted_cdf")
    return float(hi - lo)


@pytest.fixture(scope="module", params=["plate", "eight"])
def genus2(request):
    V, F = MESH[request.param]()
    assert mesh_topology(V, F)["genus"] == 2
    fg, Lam = _basis(V, F)
    x0, _ = choose_form(fg, Lam)
    return request.param, V, F, fg, Lam, x0, choose_even_form(fg.G, Lam, fg.area, x0)


def test_chosen_form_spreads_widths_no_more_than_the_default(genus2):
    name, V, F, fg, Lam, x0, ch = genus2
    before, after = _p5_p95_log_modulus(fg, Lam, x0), _p5_p95_log_modulus(fg, Lam, ch.x)
    # The default form is a point of the search: the choice can only improve on it.
    assert after <= before + 1e-12
    assert ch.spread == pytest.approx(after, abs=1e-9)
    assert ch.spread_start == pytest.approx(before, abs=1e-9)
    # On both meshes the search finds a strictly better form (measured: plate 1.193 -> 1.164,
    # eight 1.084 -> 1.002 in log, i.e. p95/p5 width 3.30 -> 3.20 and 2.96 -> 2.72).
    assert after < before - 0.02
    assert abs(np.linalg.norm(ch.x) - 1) < 1e-12 and len(ch.coefficients) == 2


def test_widths_do_not_change_with_a_complex_factor(genus2):
    # i * zeta has real part -(*omega) = omega(-Lambda x): the same |zeta| (up to the O(h) error of
    # the discrete Hodge star), so the same width spread; a real factor changes nothing at all.
    _, _, _, fg, Lam, x0, ch = genus2
    s = log_modulus_spread(fg.G, Lam, fg.area, ch.x)
    assert log_modulus_spread(fg.G, Lam, fg.area, 3.7 * ch.x) == pytest.approx(s, abs=1e-12)
    assert log_modulus_spread(fg.G, Lam, fg.area, -Lam @ ch.x) == pytest.approx(s, abs=0.05)
    B = complex_basis(Lam, x0)
    assert np.linalg.matrix_rank(B) == 4
    np.testing.assert_allclose(B[:, 0], x0 / np.linalg.norm(x0))


def test_no_form_on_a_dense_grid_is_clearly_better(genus2):
    # A brute-force search over CP^1, (cos a, sin a e^ib) on a 24 x 48 grid, independent of the
    # module's coarse grid and refinement.
    _, _, _, fg, Lam, x0, ch = genus2
    B = complex_basis(Lam, x0)
    best = np.inf
    for a in np.linspace(0, np.pi / 2, 24):
        for b in np.linspace(0, 2 * np.pi, 48, endpoint=False):
            c = np.array([np.cos(a), np.sin(a) * np.exp(1j * b)])
            x = B @ np.column_stack([c.real, c.imag]).reshape(-1)
            best = min(best, _p5_p95_log_modulus(fg, Lam, x))
    assert _p5_p95_log_modulus(fg, Lam, ch.x) <= best + 0.01


@pytest.mark.parametrize("name", ["plate", "eight"])
def test_the_conformal_map_uses_the_chosen_form_with_two_zeros(name):
    V, F = MESH[name]()
    cm = conformal_map(V, F)
    assert cm.case == "higher_genus"
    # A holomorphic form on a closed genus-2 surface has 2g - 2 = 2 zeros with multiplicity.
    assert int(cm.zero_multiplicities.sum()) == 2
    fc = cm.info["form_choice"]
    assert fc["log_spread"]["after"] <= fc["log_spread"]["before"]
    assert fc["width_ratio"]["after"] == pytest.approx(np.exp(fc["log_spread"]["after"]))
    assert min(abs(cm.periods)) == pytest.approx(1.0)
    old = conformal_map(V, F, form="uniform")
    assert "form_choice" not in old.info and int(old.zero_multiplicities.sum()) == 2


def test_unknown_form_choice_is_an_input_error():
    from geometry.errors import InputError
    V, F = meshes.double_plate()
    with pytest.raises(InputError, match="form choice"):
        conformal_map(V, F, form="best")
