"""The Gray-code sequence against OpenCV's own GrayCodePattern (generation and getProjPixel)."""
import cv2
import numpy as np
import pytest

from geometry.errors import InputError
from rig.graycode import GrayCodeLayout, decode_graycode, graycode_patterns


@pytest.mark.parametrize("size", [(1024, 768), (20, 6), (17, 33), (64, 64), (1280, 800)])
def test_patterns_equal_opencv(size):
    width, height = size
    pattern = cv2.structured_light.GrayCodePattern.create(width, height)
    ok, expected = pattern.generate()
    assert ok
    black, white = pattern.getImagesForShadowMasks(np.zeros((height, width), np.uint8),
                                                   np.zeros((height, width), np.uint8))
    expected = list(expected) + [white, black]
    ours = graycode_patterns(size)
    layout = GrayCodeLayout(width, height)
    assert ours.shape == (layout.n_images, height, width)
    assert layout.n_patterns == pattern.getNumberOfPatternImages()
    for i, (a, b) in enumerate(zip(ours, expected)):
        assert np.array_equal(a, b), f"image {i} differs"


def test_1024x768_has_42_images():
    assert GrayCodeLayout(1024, 768).n_images == 42


def _camera_view(size, cam_shape, rng):
    """Render the sequence through a smooth warp, with blur and noise: a crude camera."""
    width, height = size
    patterns = graycode_patterns(size).astype(np.float32)
    h, w = cam_shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    map_x = (u * (width - 1) / (w - 1) * 0.9 + 0.03 * width + 2.0 * np.sin(v / 7.0)).astype(np.float32)
    map_y = (v * (height - 1) / (h - 1) * 0.9 + 0.04 * height + 1.5 * np.cos(u / 9.0)).astype(np.float32)
    gain = np.linspace(0.2, 0.9, w, dtype=np.float32)[None, :] * np.ones((h, 1), np.float32)
    gain[: h // 6] = 0.05  # a shadowed band: the white/black test must reject it
    frames = []
    for p in patterns:
        img = cv2.remap(p, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        img = 10 + gain * img + rng.normal(0, 3.0, img.shape)
        frames.append(np.clip(np.round(img), 0, 255).astype(np.uint8))
    return np.stack(frames), map_x, map_y


def test_decode_matches_getprojpixel_exactly():
    rng = np.random.default_rng(4)
    size = (40, 24)
    frames, _, _ = _camera_view(size, (36, 44), rng)
    layout = GrayCodeLayout(*size)
    pattern = cv2.structured_light.GrayCodePattern.create(*size)
    maps = decode_graycode(frames, size)
    patterns = [f for f in frames[: layout.n_patterns]]
    n_ok = 0
    for y in range(frames.shape[1]):
        for x in range(frames.shape[2]):
            error, proj = pattern.getProjPixel(patterns, x, y)
            assert bool(error) == (not maps.code_ok[y, x]), (x, y)
            if not error:
                n_ok += 1
                assert (maps.column[y, x], maps.row[y, x]) == tuple(proj), (x, y)
    # Both outcomes occur, so the comparison means something.
    assert 0.2 * maps.code_ok.size < n_ok < maps.code_ok.size


def test_decode_recovers_the_warp_and_masks_shadow():
    rng = np.random.default_rng(5)
    size = (256, 128)
    frames, map_x, map_y = _camera_view(size, (120, 160), rng)
    maps = decode_graycode(frames, size)
    shadow = np.zeros(maps.valid.shape, bool)
    shadow[: 120 // 6] = True
    assert not maps.lit[shadow].any()
    assert maps.lit[~shadow].mean() > 0.95
    good = maps.valid
    assert good.mean() > 0.5
    # The decoded column is the projector pixel the camera pixel samples (floor of the map).
    err_c = np.abs(maps.column[good] - map_x[good])
    err_r = np.abs(maps.row[good] - map_y[good])
    assert np.mean(err_c <= 1.0) > 0.99 and np.mean(err_r <= 1.0) > 0.99


def test_decode_thresholds_in_image_units_and_16_bit():
    size = (32, 16)
    frames = graycode_patterns(size).astype(np.uint16) * 16  # 12-bit camera
    maps = decode_graycode(frames[:, ::2, ::2], size, white_threshold=80, black_threshold=640)
    assert maps.valid.all()
    assert np.array_equal(maps.column[0], np.arange(0, 32, 2))
    low = (frames // 40).astype(np.uint16)
    assert not decode_graycode(low, size, white_threshold=80, black_threshold=640).valid.any()


def test_decode_wrong_count_and_sizes():
    size = (32, 16)
    frames = graycode_patterns(size)
    with pytest.raises(InputError, match="needs 20 images, got 19"):
        decode_graycode(frames[:-1], size)
    bad = list(frames)
    bad[3] = bad[3][:, :-1]
    with pytest.raises(InputError, match="differ in size"):
        decode_graycode(bad, size)
