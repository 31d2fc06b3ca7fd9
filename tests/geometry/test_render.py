"""The conformal checkerboard preview, seen face-on."""
import numpy as np
import pytest

from tests.geometry import meshes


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
