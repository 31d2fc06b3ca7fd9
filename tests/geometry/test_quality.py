"""The quality measure of a conformal map: quasi-conformal ratio and flipped faces of known maps."""
import numpy as np
import pytest

from geometry.quality import conformality, flipped_faces, quasi_conformal_ratio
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
