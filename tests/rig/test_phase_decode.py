"""The phase decoder on synthetic captures whose projector coordinates are known exactly."""
import numpy as np
import pytest

from geometry.errors import InputError
from rig.exposure_fusion import fuse_exposures
from rig.patterns import PhaseShiftSequence, phase_of
from rig.phase_decode import decode_phase

H, W = 60, 80
PROJ = (1280, 800)


def _truth(rng):
    """A smooth, non-linear map from camera pixels to projector (u, v)."""
    ii, jj = np.mgrid[0:H, 0:W].astype(float)
    u = 40 + 14.5 * jj + 0.02 * (jj - 30) ** 2 + 3 * np.sin(ii / 7)
    v = 30 + 11.2 * ii + 0.5 * np.cos(jj / 5)
    return u, v


def _capture(seq, u, v, *, A=100.0, B=80.0, gamma=1.0, noise=0.0, rng=None):
    """Images of a Lambertian scene: A + B (2 L - 1) where L is the projector's linear light."""
    out = []
    for axis in seq.axes:
        x = u if axis == "columns" else v
        for period in seq.periods(axis):
            for d in seq.shifts:
                value = 0.5 + 0.5 * np.cos(phase_of(x, period) - d)
                if seq.gamma != 1.0 or gamma != 1.0:  # 8-bit pattern, projector with its own gamma
                    value = (np.round(255 * value ** (1 / seq.gamma)) / 255) ** gamma
                img = A + B * (2 * value - 1)
                if noise:
                    img = img + rng.normal(0, noise, img.shape)
                out.append(img)
    return np.stack(out).astype(np.float32)


@pytest.mark.parametrize("steps", [3, 4, 5, 7])
def test_exact_decoding_columns_and_rows(steps):
    rng = np.random.default_rng(steps)
    u, v = _truth(rng)
    seq = PhaseShiftSequence(PROJ, steps=steps, row_periods=(1024, 128, 16))
    maps = decode_phase(_capture(seq, u, v), seq, full_scale=None)
    assert maps.valid.all()
    assert np.max(np.abs(maps.column - u)) < 1e-3
    assert np.max(np.abs(maps.row - v)) < 1e-3
    assert np.allclose(maps.mean, 100, atol=1e-3) and np.allclose(maps.modulation, 80, atol=1e-2)


@pytest.mark.parametrize("steps", [3, 4, 6])
def test_exact_decoding_rows_only(steps):
    """Horizontal fringes only: rows decoded, columns NaN everywhere (the sequence has none)."""
    u, v = _truth(None)
    seq = PhaseShiftSequence(PROJ, steps=steps, column_periods=(), row_periods=(1024, 128, 16))
    maps = decode_phase(_capture(seq, u, v), seq, full_scale=None)
    assert maps.valid.all() and maps.stats["axes"] == ["rows"]
    assert np.max(np.abs(maps.row - v)) < 1e-3
    assert np.isnan(maps.column).all() and np.isinf(maps.coord_std).all()
    assert np.isfinite(maps.row_std).all() and maps.stats["row_quantum"] == 0 and "column_quantum" not in maps.stats
    assert np.allclose(maps.modulation, 80, atol=1e-2)


def test_noise_estimate_matches_theory():
    rng = np.random.default_rng(5)
    u, v = _truth(rng)
    sigma, B = 2.0, 40.0
    for steps in (3, 4, 6):
        seq = PhaseShiftSequence(PROJ, steps=steps)
        maps = decode_phase(_capture(seq, u, v, B=B, noise=sigma, rng=rng), seq, full_scale=None)
        theory = np.sqrt(2 / steps) * sigma / B
        assert abs(maps.phase_noise / theory - 1) < 0.2, steps
        measured = np.sqrt(np.mean((maps.column - u)[maps.valid] ** 2)) * 2 * np.pi / seq.column_periods[-1]
        assert abs(measured / theory - 1) < 0.2, steps
        if steps > 3:
            assert abs(maps.noise_sigma / sigma - 1) < 0.1
        assert maps.stats["unwrap_failures"] == 0


@pytest.mark.parametrize("steps", [3, 4])
def test_residual_gamma_is_compensated(steps):
    """Patterns pre-corrected for gamma 1.8 on a projector of gamma 2.5 leave a periodic error."""
    u, v = _truth(None)

    def rms(gamma_measured, compensate):
        seq = PhaseShiftSequence(PROJ, steps=steps, gamma=gamma_measured)
        maps = decode_phase(_capture(seq, u, v, A=110, B=90, gamma=2.5), seq, full_scale=None,
                            compensate=compensate)
        return np.sqrt(np.mean((maps.column - u) ** 2))

    floor = rms(2.5, False)  # gamma known exactly: only the 8-bit steps of the patterns remain
    raw, fixed = rms(1.8, False), rms(1.8, True)
    assert raw > 3 * floor and raw > 0.03  # projector pixels: a visible ripple in the surface
    assert fixed < raw / 3
    assert fixed < (1.3 if steps == 4 else 3.5) * floor


def test_masks_shadow_saturation_low_modulation():
    rng = np.random.default_rng(8)
    u, v = _truth(rng)
    seq = PhaseShiftSequence(PROJ, steps=4)
    images = _capture(seq, u, v, A=120, B=100)
    images[:, :10, :] = 30.0  # shadow: ambient only
    images[:, 20:25, :] = np.clip(images[:, 20:25, :] * 3, 0, 255)  # saturated band
    images[:, 40:45, :] = 120 + (images[:, 40:45, :] - 120) * 0.04  # very low modulation
    images = np.round(images).astype(np.uint8)
    maps = decode_phase(images, seq)
    assert maps.masks["shadow"][:10].all() and not maps.valid[:10].any()
    assert maps.masks["saturated"][20:25].mean() > 0.5 and not maps.valid[20:25][maps.masks["saturated"][20:25]].any()
    assert maps.masks["low_modulation"][40:45].all() and not maps.valid[40:45].any()
    ok = maps.valid
    assert ok[50:].all() and np.max(np.abs(maps.column[ok] - u[ok])) < 0.2
    assert np.isnan(maps.column[~ok]).all()


def test_bad_input_names_what_is_wrong():
    seq = PhaseShiftSequence(PROJ, steps=4)
    good = [np.zeros((H, W), np.uint8)] * seq.count
    with pytest.raises(InputError, match="needs 12 images, got 11"):
        decode_phase(good[:-1], seq)
    with pytest.raises(InputError, match=r"image\(s\) \[3\].*missing"):
        decode_phase(good[:3] + [None] + good[4:], seq)
    with pytest.raises(InputError, match=r"differ in size.*image\(s\) \[5\]"):
        decode_phase(good[:5] + [np.zeros((H, W + 1), np.uint8)] + good[6:], seq)
    with pytest.raises(InputError, match="no images"):
        decode_phase([], seq)
    with pytest.raises(InputError, match="sequence"):
        decode_phase(good, None)


def test_exposure_fusion_picks_the_best_unsaturated_exposure():
    rng = np.random.default_rng(9)
    u, v = _truth(rng)
    seq = PhaseShiftSequence(PROJ, steps=4)
    base = _capture(seq, u, v, A=60, B=50)
    # a scene half bright (left), half dark (right)
    gain = np.where(np.arange(W) < W // 2, 5.0, 0.5)[None, None, :]
    captures, exposures = [], (1.0, 3.0)
    for e in exposures:
        img = base * gain * e / 3.0 + rng.normal(0, 1.0, base.shape)
        captures.append(np.clip(np.round(img), 0, 255).astype(np.uint8))
    fused, choice, saturated = fuse_exposures(captures, seq, exposures=exposures)
    assert (choice[:, : W // 2] == 0).mean() > 0.95  # bright side: the short exposure
    assert (choice[:, W // 2:] == 1).mean() > 0.95  # dark side: the long one
    maps = decode_phase(fused, seq, full_scale=None, saturated=saturated)
    assert maps.valid.mean() > 0.97
    assert np.sqrt(np.mean((maps.column - u)[maps.valid] ** 2)) < 0.1
    for single in captures:  # each exposure alone loses one half (saturated or too dark)
        assert decode_phase(single, seq).valid.mean() < 0.8 or \
            np.sqrt(np.nanmean((decode_phase(single, seq).column - u) ** 2)) > 0.1


@pytest.fixture(scope="module")
def board_sim():
    """A tilted board 500 mm away with a real rig's noise (3.4 grey levels at 110) and depth-dependent
    defocus, as the simulator renders any projector image: the truth of every camera pixel's
    projector column and row is known."""
    from sim.rigs import flat_board, rig_at
    from sim.structured_light_sim import StructuredLightSim, real_rig_optics

    rig = rig_at(500, 150, camera_size=(320, 256), camera_fov_mm=220, projector_fov_mm=400)
    V, F, _ = flat_board(rig, 500, 300, 250, tilt_deg=20)
    sim = StructuredLightSim(V, F, rig, real_rig_optics(focus_mm=480, aperture_px=3))
    return sim, sim.truth(0.0)


@pytest.mark.parametrize("axes", ["rows", "both"])
@pytest.mark.parametrize("steps", [4, 5])
def test_fringes_the_other_way_or_both_ways_against_the_simulator(board_sim, axes, steps):
    """The RMS error of each decoded axis against the truth is the predicted std (within 1.2x)."""
    from rig.patterns import default_periods, phase_patterns

    sim, truth = board_sim
    pw, ph = sim.rig.projector.size
    seq = PhaseShiftSequence((pw, ph), steps=steps, column_periods=default_periods(pw) if axes == "both" else (),
                             row_periods=default_periods(ph, finest=16.0), gamma=2.2)
    images = sim.render_sequence(phase_patterns(seq), 0.0, rng=np.random.default_rng(steps))
    maps = decode_phase(images, seq)
    ok = maps.valid & truth.lit
    assert ok.sum() > 0.99 * truth.lit.sum()
    checks = [(maps.row, maps.row_std, 1)]
    if axes == "both":
        checks.append((maps.column, maps.coord_std, 0))
    else:
        assert np.isnan(maps.column).all()
    for value, std, axis in checks:
        err = value[ok] - truth.proj_uv[..., axis][ok]
        rms, predicted = np.sqrt(np.mean(err ** 2)), np.sqrt(np.mean(std[ok].astype(float) ** 2))
        assert 1 / 1.2 < rms / predicted < 1.2, (axis, rms, predicted)
        assert rms < 0.2
        assert np.isinf(std[~maps.valid]).all()


def test_phase_rows_for_live_scans_and_their_recordings(tmp_path, capsys):
    """`rig scan --sequence phase-rows` projects horizontal fringes only (a projector above the camera):
    the maps hold rows and no columns, and its recording (gamma frames first) replays to the same maps."""
    import json

    from rig.calibration import calibration_document, save_calibration
    from rig.camera_model import default_rig
    from rig.cli import main

    rig = default_rig().scaled(0.15)
    cal = save_calibration(tmp_path / "calibration.json", calibration_document(
        camera=rig.camera, projector=rig.projector, R_proj_from_cam=rig.R_proj_from_cam,
        t_proj_from_cam=rig.t_proj_from_cam, turntable_axis_point_cam=rig.turntable_axis_point_cam,
        turntable_axis_dir_cam=rig.turntable_axis_dir_cam, rms={}))
    rec = tmp_path / "recording"
    assert main(["scan", "--sim", "--object", "sample:ring", "--views", "1", "--calibration", str(cal),
                 "--sequence", "phase-rows", "--out", str(tmp_path / "a"), "--save-captures", str(rec), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["sequence"]["column_periods"] == [] and summary["sequence"]["row_periods"][-1] == 16
    assert summary["images_per_view"] == 12 and summary["gamma_measured"]
    assert len(list(rec.glob("frame_*.png"))) == 9 + 12
    live = np.load(tmp_path / "a" / "views" / "00" / "maps.npz")
    valid = live["valid"]
    assert valid.mean() > 0.1 and np.isfinite(live["row"][valid]).all() and np.isnan(live["column"]).all()
    assert main(["scan", "--captures", str(rec / "frame_%04d.png"), "--calibration", str(cal), "--views", "1",
                 "--sequence", "phase-rows", "--out", str(tmp_path / "b")]) == 0
    replay = np.load(tmp_path / "b" / "views" / "00" / "maps.npz")
    assert np.array_equal(replay["valid"], valid) and np.array_equal(replay["row"][valid], live["row"][valid])
    capsys.readouterr()
    assert main(["scan", "--captures", str(rec / "frame_000*.png"), "--calibration", str(cal), "--views", "1",
                 "--sequence", "phase-rows", "--out", str(tmp_path / "c")]) == 3
    assert "per level of the rows" in capsys.readouterr().err
    with pytest.raises(InputError, match="needs rows and columns"):
        from rig.scanning import scan_job

        scan_job(tmp_path / "d", "sample:ring", views=1, patterns="phase-rows", triangulation="ray")
