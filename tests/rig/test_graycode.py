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


# -- sub-pixel codes on both axes, against the simulator's truth ---------------------------------------
# A real recording (projector 620 mm above the camera, 3.6 m away) kept sub-pixel columns on only 21%
# to 80% of the board: the runs and crossings were built on all 20 bits with OpenCV's threshold on
# each. Each case below fails on that code (measured when written: the share of lit board pixels
# whose column is within 0.1 px of the truth was 0.45 with weak row bits, 0.60 with weak flipping
# bits; of the pixels a plain decode keeps in a dim capture, 0.80 got such a column and 0.19 a row).

TOL_PX = 0.1


@pytest.fixture(scope="module")
def board():
    """A tilted board 600 mm away, about 1.7 camera pixels per projector pixel, a real rig's noise and
    defocus: the truth, and the 42 images of OpenCV's Gray code with rows."""
    from sim.rigs import flat_board, rig_at
    from sim.structured_light_sim import StructuredLightSim, real_rig_optics

    rig = rig_at(600, 200, camera_size=(400, 320), camera_fov_mm=300, projector_fov_mm=1300)
    V, F, _ = flat_board(rig, 600, 330, 270, tilt_deg=20)
    sim = StructuredLightSim(V, F, rig, real_rig_optics(focus_mm=580, aperture_px=3))
    patterns = graycode_patterns(rig.projector.size)
    images = sim.render_sequence(patterns, 0.0, rng=np.random.default_rng(0))
    return sim, rig.projector.size, patterns, sim.truth(0.0), images


def _close(maps, truth, axis):
    """Pixels whose decoded coordinate (0: column, 1: row) is within TOL_PX of the truth."""
    value = maps.column if axis == 0 else maps.row
    return maps.valid & truth.lit & (np.abs(value - truth.proj_uv[..., axis]) < TOL_PX)


def test_a_weak_row_bit_does_not_break_the_columns(board):
    from rig.scanning import graycode_maps

    sim, size, _, truth, images = board
    layout = GrayCodeLayout(*size)
    rng = np.random.default_rng(1)
    rr, cc = np.nonzero(truth.lit)
    pick = rng.choice(len(rr), len(rr) // 6, replace=False)  # one pixel in six: one row bit unreadable
    weak_bit = rng.integers(0, layout.n_row_bits, len(pick))
    images = images.copy()
    first = 2 * layout.n_col_bits
    for j in range(layout.n_row_bits):
        at = pick[weak_bit == j]
        pair = images[first + 2 * j: first + 2 * j + 2, rr[at], cc[at]].astype(int)
        images[first + 2 * j: first + 2 * j + 2, rr[at], cc[at]] = (pair.sum(axis=0) // 2).astype(np.uint8)
    maps = graycode_maps(images, size)
    assert _close(maps, truth, 0).sum() > 0.95 * truth.lit.sum()
    # the weakened pixels themselves: their column is as good as any
    weak = np.zeros(truth.lit.shape, bool)
    weak[rr[pick], cc[pick]] = True
    from rig.graycode import subpixel_codes

    full_range = (1 << layout.n_col_bits, 1 << layout.n_row_bits)
    columns = subpixel_codes(images, decode_graycode(images, full_range), full_range, "columns")
    assert np.mean(np.abs(columns.value[weak] - truth.proj_uv[..., 0][weak]) < TOL_PX) > 0.95


def test_a_pixel_weak_in_the_flipping_bit_carries_the_crossing(board):
    """Where a column boundary passes within 0.08 px of a pixel, its pattern and inverse are made
    nearly equal (|difference| <= 3, under OpenCV's 5), as they are where they cross."""
    from rig.graycode import gray_code
    from rig.scanning import graycode_maps

    sim, size, _, truth, images = board
    layout = GrayCodeLayout(*size)
    u = truth.proj_uv[..., 0]
    code = np.floor(np.nan_to_num(u, nan=-9.0) + 0.5).astype(int)
    pair = truth.lit[:, :-1] & truth.lit[:, 1:] & (np.abs(np.diff(code, axis=1)) == 1)
    r0, c0 = np.nonzero(pair)
    k0, k1 = code[r0, c0], code[r0, c0 + 1]
    boundary = np.maximum(k0, k1) - 0.5
    cw = np.where(np.abs(u[r0, c0] - boundary) < np.abs(u[r0, c0 + 1] - boundary), c0, c0 + 1)
    close = np.abs(u[r0, cw] - boundary) < 0.08
    r0, cw, k0, k1 = r0[close], cw[close], k0[close], k1[close]
    assert len(r0) > 0.1 * truth.lit.sum()
    bit = layout.n_col_bits - 1 - np.log2(gray_code(k0) ^ gray_code(k1)).astype(int)
    images = images.copy()
    a, b = images[2 * bit, r0, cw].astype(float), images[2 * bit + 1, r0, cw].astype(float)
    mid, half = (a + b) / 2, (a - b) / 2
    shrink = np.minimum(1.0, 1.5 / np.maximum(np.abs(half), 1e-9))
    images[2 * bit, r0, cw] = np.round(mid + half * shrink).astype(np.uint8)
    images[2 * bit + 1, r0, cw] = np.round(mid - half * shrink).astype(np.uint8)
    assert not decode_graycode(images, (1 << layout.n_col_bits, 1 << layout.n_row_bits)).code_ok[r0, cw].any()
    maps = graycode_maps(images, size)
    close_col = _close(maps, truth, 0)
    assert close_col.sum() > 0.98 * truth.lit.sum()
    assert close_col[r0, cw].mean() > 0.95


@pytest.mark.parametrize("exposure", [0.55, 0.7])
def test_dim_captures_keep_sub_pixel_codes(board, exposure):
    from rig.scanning import graycode_maps

    sim, size, patterns, truth, _ = board
    images = sim.render_sequence(patterns, 0.0, exposure=exposure, rng=np.random.default_rng(2))
    plain = decode_graycode(images, size).valid & truth.lit  # what OpenCV's getProjPixel keeps
    assert plain.sum() > 0.5 * truth.lit.sum()
    maps = graycode_maps(images, size)
    assert _close(maps, truth, 0)[plain].mean() > 0.95
    both = _close(maps, truth, 0) & _close(maps, truth, 1)
    assert both[plain].mean() > 0.95
    assert (maps.valid & truth.lit).sum() >= plain.sum()


def test_sub_pixel_columns_and_rows_match_the_truth_and_their_predicted_std(board):
    from rig.scanning import graycode_maps

    sim, size, _, truth, images = board
    maps = graycode_maps(images, size)
    ok = maps.valid & truth.lit
    assert ok.sum() > 0.98 * truth.lit.sum()
    assert maps.stats["column_quantum"] == 0 and maps.stats["row_quantum"] == 0
    assert maps.stats["axes"] == ["columns", "rows"]
    assert np.isinf(maps.coord_std[~maps.valid]).all() and np.isinf(maps.row_std[~maps.valid]).all()
    for value, std, axis in ((maps.column, maps.coord_std, 0), (maps.row, maps.row_std, 1)):
        sub = ok & (std < 0.2)  # interpolated between two crossings
        assert sub.sum() > 0.97 * ok.sum()
        err = value[sub] - truth.proj_uv[..., axis][sub]
        rms, predicted = np.sqrt(np.mean(err ** 2)), np.sqrt(np.mean(std[sub].astype(float) ** 2))
        assert rms < 0.05  # whole pixels: 0.29
        assert 1 / 1.2 < rms / predicted < 1.2, (axis, rms, predicted)


def test_columns_only_and_whole_pixel_maps(board):
    from rig.scanning import graycode_maps

    sim, size, _, truth, images = board
    layout = GrayCodeLayout(*size)
    columns_only = np.concatenate([images[:2 * layout.n_col_bits], images[-2:]])
    maps = graycode_maps(columns_only, size, rows=False)
    assert maps.row is None and maps.row_std is None and "row_quantum" not in maps.stats
    assert _close(maps, truth, 0).sum() > 0.98 * truth.lit.sum()
    whole = graycode_maps(images, size, subpixel=False)
    assert whole.stats["column_quantum"] == 1 and whole.stats["row_quantum"] == 1
    assert np.array_equal(whole.valid, decode_graycode(images, (1 << layout.n_col_bits, 1 << layout.n_row_bits)).valid)
    err = (whole.row - truth.proj_uv[..., 1])[whole.valid & truth.lit]
    assert 0.2 < np.sqrt(np.mean(err ** 2)) < 0.4  # a whole pixel: 1 / sqrt(12)


@pytest.mark.parametrize("projector_fov_mm", [1300, 2600])  # 1.7 and 3.4 camera pixels per projector pixel
def test_sub_pixel_codes_over_samplings_and_camera_orientations(projector_fov_mm):
    """Each axis finds its crossings along the camera direction it changes along: a camera turned a
    quarter turn (the images transposed) gives the transposed maps."""
    from rig.scanning import graycode_maps
    from sim.rigs import flat_board, rig_at
    from sim.structured_light_sim import StructuredLightSim, real_rig_optics

    rig = rig_at(600, 200, camera_size=(400, 320), camera_fov_mm=300, projector_fov_mm=projector_fov_mm)
    V, F, _ = flat_board(rig, 600, 330, 270, tilt_deg=20)
    sim = StructuredLightSim(V, F, rig, real_rig_optics(focus_mm=580, aperture_px=3))
    truth = sim.truth(0.0)
    images = sim.render_sequence(graycode_patterns(rig.projector.size), 0.0, rng=np.random.default_rng(4))
    maps = graycode_maps(images, rig.projector.size)
    ok = maps.valid & truth.lit
    assert ok.sum() > 0.98 * truth.lit.sum()
    for value, std, axis in ((maps.column, maps.coord_std, 0), (maps.row, maps.row_std, 1)):
        sub = ok & (std < 0.2)
        assert sub.sum() > 0.97 * truth.lit.sum()
        err = value[sub] - truth.proj_uv[..., axis][sub]
        assert 1 / 1.2 < np.sqrt(np.mean(err ** 2)) / np.sqrt(np.mean(std[sub].astype(float) ** 2)) < 1.2
    turned = graycode_maps(np.ascontiguousarray(images.transpose(0, 2, 1)), rig.projector.size)
    assert np.array_equal(turned.valid, maps.valid.T)
    assert np.allclose(turned.column, maps.column.T, equal_nan=True, atol=1e-4)
    assert np.allclose(turned.row, maps.row.T, equal_nan=True, atol=1e-4)
