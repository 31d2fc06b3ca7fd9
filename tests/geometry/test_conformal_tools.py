"""The pieces around the conformal core: quality measure, solver adapter, preview rendering."""
import numpy as np
import pytest
import scipy.sparse as sp

from geometry.conformal import conformal_map
from geometry.quality import conformality, flipped_faces, quasi_conformal_ratio
from geometry.sparse_solve import factorize
from tests.geometry import meshes


def test_quasi_conformal_ratio_of_known_maps():
    V, F, _ = meshes.flat_rectangle(2, 1, n_vertices=400)
    z = V[:, 0] + 1j * V[:, 1]
    rot = np.exp(0.7j) * 3.0 * z          # similarity: ratio 1
    np.testing.assert_allclose(quasi_conformal_ratio(V, F, rot[F]), 1.0, atol=1e-12)
    stretch = 2 * V[:, 0] + 1j * V[:, 1]  # affine stretch: ratio 2
    np.testing.assert_allclose(quasi_conformal_ratio(V, F, stretch[F]), 2.0, rtol=1e-12)
    mirror = np.conj(z)
    assert len(flipped_faces(V, F, mirror[F])) == len(F)
    q = conformality(V, F, stretch[F])
    assert q["qc_mean"] == pytest.approx(2.0) and q["flipped"] == 0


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


def test_render_checkerboard(tmp_path):
    cv2 = pytest.importorskip("cv2")
    pytest.importorskip("open3d")
    from geometry.render import render_png

    V, F, _ = meshes.flat_rectangle(1, 1, n_vertices=400)
    uv = (V[:, 0] + 1j * V[:, 1])[F]
    frame = (np.array([0.5, 0.5, 0.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, -1.0]))
    path = render_png(tmp_path / "c.png", V, F, uv=uv, checks=2, width=200, height=200, frame=frame)
    img = cv2.imread(str(path))[:, :, ::-1].astype(int)
    red = (img[:, :, 0] > 120) & (img[:, :, 1] < 80)
    light = (img[:, :, 0] > 150) & (img[:, :, 1] > 150) & (img.sum(2) < 3 * 250)
    # the square seen face-on fills most of the frame, half red and half light squares
    assert red.mean() == pytest.approx(light.mean(), rel=0.1)
    assert red.mean() + light.mean() > 0.7
    # the four quadrants alternate: red in exactly two diagonal ones
    q = [red[:100, :100].mean(), red[:100, 100:].mean(), red[100:, :100].mean(), red[100:, 100:].mean()]
    assert sorted(np.round(q).tolist()) == [0, 0, 1, 1] and round(q[0]) == round(q[3])
