"""Pattern layout and values against the formulas in rig.patterns."""
import numpy as np
import pytest

from geometry.errors import InputError
from rig.patterns import (DEFAULT_COLUMN_PERIODS, PhaseShiftSequence, coords_of, default_periods, phase_of,
                          phase_patterns)


def test_layout_and_values():
    seq = PhaseShiftSequence((64, 40), steps=4, column_periods=(70, 9, 3), row_periods=(48, 6))
    pats = phase_patterns(seq)
    assert pats.shape == (seq.count, 40, 64) == (20, 40, 64) and pats.dtype == np.uint8
    assert seq.index("rows", 1, 3) == 19 and seq.index("columns", 2, 0) == 8
    u = np.arange(64)
    for level, period in enumerate(seq.column_periods):
        for k in range(4):
            img = pats[seq.index("columns", level, k)]
            assert np.all(img == img[0])  # vertical stripes
            want = np.round(255 * (0.5 + 0.5 * np.cos(2 * np.pi * (u + 0.5) / period - k * np.pi / 2)))
            assert np.array_equal(img[0], want)
    img = pats[seq.index("rows", 0, 1)]
    assert np.all(img == img[:, :1])  # horizontal stripes


def test_rows_only_layout():
    """Horizontal fringes only (a projector above the camera): the rows come first, nothing else."""
    seq = PhaseShiftSequence((64, 40), steps=3, column_periods=(), row_periods=(48, 6))
    assert seq.axes == ("rows",) and seq.count == 6 and "rows" in seq.describe() and "columns" not in seq.describe()
    assert seq.index("rows", 0, 0) == 0 and seq.index("rows", 1, 2) == 5
    pats = phase_patterns(seq)
    assert pats.shape == (6, 40, 64)
    v = np.arange(40)
    for level, period in enumerate(seq.row_periods):
        for k in range(3):
            img = pats[seq.index("rows", level, k)]
            want = np.round(255 * (0.5 + 0.5 * np.cos(2 * np.pi * (v + 0.5) / period - 2 * np.pi * k / 3)))
            assert np.array_equal(img, np.repeat(want[:, None], 64, axis=1))
    assert PhaseShiftSequence.from_json(seq.to_json()) == seq
    with pytest.raises(InputError, match="column or row periods"):
        PhaseShiftSequence((64, 40), column_periods=(), row_periods=())


def test_gamma_precorrection_gives_linear_light():
    seq = PhaseShiftSequence((200, 10), steps=3, column_periods=(210, 25), gamma=2.2)
    pats = phase_patterns(seq)
    light = (pats[3, 0] / 255.0) ** 2.2
    want = 0.5 + 0.5 * np.cos(phase_of(np.arange(200), 25))
    assert np.max(np.abs(light - want)) < 0.02  # 8-bit steps are coarse where the light is dim


def test_phase_coordinate_roundtrip_and_default_periods():
    u = np.linspace(-0.5, 1279.5, 101)
    assert np.allclose(coords_of(phase_of(u, 20.0), 20.0), u)
    assert default_periods(1280) == (1360.0, 160.0, 20.0) == DEFAULT_COLUMN_PERIODS
    p = default_periods(800, finest=16)
    assert p[0] >= 800 and p[-1] == 16 and all(a / b <= 8.0 + 1e-9 for a, b in zip(p, p[1:]))


@pytest.mark.parametrize("kwargs, match", [
    ({"steps": 2}, "at least 3 steps"),
    ({"column_periods": (1000, 100)}, "shorter than the projector"),
    ({"column_periods": (1400, 160, 160)}, "decrease"),
    ({"row_periods": (500, 60)}, "shorter than the projector"),
    ({"gamma": 0}, "gamma"),
])
def test_bad_sequences(kwargs, match):
    with pytest.raises(InputError, match=match):
        PhaseShiftSequence((1280, 800), **kwargs)


def test_json_roundtrip():
    seq = PhaseShiftSequence((1280, 800), steps=5, row_periods=(1024, 128, 16), gamma=2.0)
    assert PhaseShiftSequence.from_json(seq.to_json()) == seq


@pytest.mark.parametrize("gamma, bits", [(1.8, 8), (2.2, 12), (2.6, 8)])
def test_gamma_is_measured_from_grey_frames(gamma, bits):
    """The simulator's projector gamma is recovered from captures of uniform grey frames."""
    from rig.camera_model import default_rig
    from rig.patterns import fit_gamma, gamma_patterns
    from sim.samples import sample_object
    from sim.structured_light_sim import SimOptics, StructuredLightSim

    rig = default_rig().scaled(0.2)
    V, F = sample_object("dome")
    sim = StructuredLightSim(V, F, rig, SimOptics(projector_gamma=gamma, bits=bits))
    frames = sim.render_sequence(gamma_patterns(rig.projector.size), 0.0, rng=np.random.default_rng(0))
    assert abs(fit_gamma(frames, full_scale=(1 << bits) - 1) - gamma) < 0.02
    with pytest.raises(InputError, match="well-lit"):
        fit_gamma(np.zeros_like(frames))
    with pytest.raises(InputError, match="0 and 255"):
        gamma_patterns((10, 10), levels=(10, 255, 40, 60))
