"""The sparse solver adapter: factor once, solve many, and the SuperLU fallback gives the same map."""
import numpy as np
import pytest
import scipy.sparse as sp

from geometry.conformal import conformal_map
from geometry.sparse_solve import factorize
from tests.geometry import meshes


@pytest.mark.parametrize("method", ["cholmod", "superlu"])
def test_factor_once_solve_many(method):
    pytest.importorskip("sksparse.cholmod") if method == "cholmod" else None
    rng = np.random.default_rng(0)
    A = sp.random(300, 300, density=0.02, random_state=1)
    A = (A @ A.T + 3 * sp.eye(300)).tocsc()
    f = factorize(A, method)
    B = rng.standard_normal((300, 4)) + 1j * rng.standard_normal((300, 4))
    X = f.solve(B)
    np.testing.assert_allclose(A @ X, B, atol=1e-10)
    np.testing.assert_allclose(A @ f.solve(B[:, 0].real), B[:, 0].real, atol=1e-10)


def test_superlu_fallback_gives_the_same_map(monkeypatch):
    V, F = meshes.torus(3.0, 1.0, n_vertices=1500)
    a = conformal_map(V, F)
    monkeypatch.setenv("LEAFWEAVE_SOLVER", "superlu")
    b = conformal_map(V, F)
    assert b.info["solver"] == "superlu"
    assert complex(*a.info["tau"]) == pytest.approx(complex(*b.info["tau"]), rel=1e-9)
