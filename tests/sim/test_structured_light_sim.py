"""The simulator against independent truths, and the scanner's accuracy against the simulator's truth."""
import numpy as np
import pytest

from rig.camera_model import default_rig
from rig.graycode import decode_graycode, graycode_patterns
from rig.patterns import PhaseShiftSequence, phase_patterns
from rig.phase_decode import decode_phase
from rig.triangulate import triangulate
from sim.samples import SAMPLE_NAMES, sample_object
from sim.structured_light_sim import SimOptics, StructuredLightSim

SMALL = 0.5  # camera at 640 x 512: the per-pixel physics is the same, four times fewer pixels


@pytest.fixture(scope="module")
def ring_sim():
    rig = default_rig().scaled(SMALL)
    V, F = sample_object("ring")
    return StructuredLightSim(V, F, rig, SimOptics())


@pytest.mark.parametrize("name", SAMPLE_NAMES)
def test_sample_objects_are_closed_outward_and_about_150mm(name):
    V, F = sample_object(name)
    edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)  # closed 2-manifold (every edge has two faces)
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    signed_volume = np.einsum("ij,ij->i", A, np.cross(B, C)).sum() / 6
    assert signed_volume > 0  # counter-clockwise seen from outside
    extent = V.max(0) - V.min(0)
    assert 100 <= extent.max() <= 160
    chi = len(V) - len(counts) + len(F)
    assert chi == (0 if name == "ring" else 2)


def test_truth_points_lie_on_the_mesh_and_project_to_their_pixel_centres(ring_sim):
    view = ring_sim.truth(0.4)
    cam = ring_sim.rig.camera
    rows, cols = np.nonzero(view.hit)
    P = view.points_cam[rows, cols]
    px = cam.project(P)
    assert np.max(np.abs(px - np.stack([cols, rows], 1))) < 1e-6  # OpenCV pixel-centre convention
    # on the mesh: distance to the surface (Open3D, independent of the float64 refinement)
    import open3d as o3d
    R, t = ring_sim.cam_from_object(0.4)
    P_obj = (P - t) @ R
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(ring_sim.V.astype(np.float32)), o3d.core.Tensor(ring_sim.F.astype(np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(P_obj.astype(np.float32))).numpy()
    assert np.max(d) < 1e-3
    assert np.allclose(P_obj, view.points_obj[rows, cols])
    # projector coordinates agree with projecting the truth into the projector
    uv = ring_sim.rig.projector.project(ring_sim.rig.cam_to_proj(P))
    assert np.allclose(uv, view.proj_uv[rows, cols])
    assert 0.05 < view.hit.mean() < 0.6 and view.lit.sum() < view.hit.sum()  # some self-shadow


def test_radiometry_white_black_and_shadow(ring_sim):
    o = ring_sim.optics
    pw, ph = ring_sim.rig.projector.size
    view = ring_sim.truth(0.0)
    white = ring_sim.expected(np.full((ph, pw), 255, np.uint8), 0.0)
    black = ring_sim.expected(np.zeros((ph, pw), np.uint8), 0.0)
    k = o.signal_electrons * o.gain
    lit, shadow = view.lit, view.hit & ~view.lit
    assert np.allclose(white[lit], k * view.albedo[lit] * (view.shading[lit] + o.ambient), rtol=1e-4)
    assert np.allclose(black[view.hit], k * view.albedo[view.hit] * o.ambient, rtol=1e-4)
    assert np.allclose(white[shadow], black[shadow])  # shadowed pixels see only the ambient light
    assert np.all(white[~view.hit] == 0)
    # gamma: half the 8-bit level gives (128/255)^gamma of the light
    half = ring_sim.expected(np.full((ph, pw), 128, np.uint8), 0.0)
    ratio = (half[lit] - black[lit]) / (white[lit] - black[lit])
    assert np.allclose(ratio, (128 / 255) ** o.projector_gamma, rtol=1e-3)


def test_sensor_noise_quantisation_and_saturation():
    rig = default_rig().scaled(0.15)
    V, F = sample_object("dome")
    for bits in (8, 12):
        o = SimOptics(bits=bits)
        sim = StructuredLightSim(V, F, rig, o, albedo=0.7)
        pw, ph = rig.projector.size
        grey = np.full((ph, pw), 200, np.uint8)
        rng = np.random.default_rng(4)
        shots = np.stack([sim.render(grey, 0.0, rng=rng) for _ in range(60)]).astype(float)
        assert shots.dtype == float and sim.render(grey, 0.0, rng=rng).dtype == (np.uint8 if bits == 8 else np.uint16)
        mean = sim.expected(grey, 0.0)
        px = sim.truth(0.0).lit & (mean > 20)
        var = shots[:, px].var(axis=0, ddof=1)
        theory = o.noise_sigma(mean[px]) ** 2 + 1 / 12
        assert abs(var.mean() / theory.mean() - 1) < 0.1
        hot = sim.render(grey, 0.0, exposure=5.0, rng=rng)
        assert hot.max() == o.max_value and hot[px].mean() > 0.9 * o.max_value


def _theoretical_phase_noise(sim, seq, angle, valid):
    """sqrt(2/N) sigma / B per pixel from the simulator's noise model and noise-free images."""
    pats = phase_patterns(seq)
    N = seq.steps
    fine = [seq.index("columns", len(seq.column_periods) - 1, k) for k in range(N)]
    clean = np.stack([sim.expected(pats[i], angle) for i in fine])
    S = sum(clean[k] * np.sin(d) for k, d in enumerate(seq.shifts))
    C = sum(clean[k] * np.cos(d) for k, d in enumerate(seq.shifts))
    B = 2 / N * np.hypot(S, C)
    sigma2 = sim.optics.noise_sigma(clean.mean(0)) ** 2 + 1 / 12  # shot + read + quantisation
    return np.sqrt(np.mean((2 / N) * sigma2[valid] / B[valid] ** 2))


@pytest.mark.parametrize("scale", [SMALL, pytest.param(1.0, marks=pytest.mark.slow)])
def test_scan_accuracy_against_ground_truth(ring_sim, scale):
    """Matte object, default rig and noise: RMS point error <= 0.05 mm, unwrap failures <= 1e-5 of
    valid pixels, estimated phase noise within 20% of sqrt(2/N) sigma / B (and so is the real one).
    The full 1280 x 1024 camera is the default rig itself; the half-size one is the quick check."""
    if scale == SMALL:
        sim = ring_sim
    else:
        V, F = sample_object("ring")
        sim = StructuredLightSim(V, F, default_rig(), SimOptics())
    seq = PhaseShiftSequence(sim.rig.projector.size, gamma=sim.optics.projector_gamma)
    rng = np.random.default_rng(7)
    angle = 1.1
    images = sim.render_sequence(phase_patterns(seq), angle, rng=rng)
    maps = decode_phase(images, seq)
    view = sim.truth(angle)
    v = maps.valid
    assert v.sum() > 0.85 * view.lit.sum()
    col_err = maps.column[v] - view.proj_uv[..., 0][v]
    failures = int(np.sum(np.abs(col_err) > seq.column_periods[-1] / 2))
    assert failures <= 1e-5 * v.sum()
    theory = _theoretical_phase_noise(sim, seq, angle, v)
    assert abs(maps.phase_noise / theory - 1) < 0.2
    measured = np.sqrt(np.mean(col_err ** 2)) * 2 * np.pi / seq.column_periods[-1]
    assert abs(measured / theory - 1) < 0.2
    # the per-pixel predicted standard deviation is honest: errors / predicted ~ N(0, 1)
    assert abs(np.std(col_err / maps.coord_std[v]) - 1) < 0.1
    cloud, P = triangulate(maps, sim.rig, return_map=True)
    good = np.isfinite(P[..., 2])
    assert good.sum() > 0.95 * v.sum()
    err = np.linalg.norm(P[good] - view.points_cam[good], axis=1)
    assert np.sqrt(np.mean(err ** 2)) <= 0.05
    # normals face the camera and agree with the truth's shading normals
    n_true = view.normals_cam[cloud.pixels[:, 0], cloud.pixels[:, 1]]
    assert np.median(np.einsum("ij,ij->i", cloud.normals, n_true)) > 0.99


def test_graycode_and_phase_decoders_agree_on_the_projector_column(ring_sim):
    sim = ring_sim
    rng = np.random.default_rng(11)
    seq = PhaseShiftSequence(sim.rig.projector.size, gamma=sim.optics.projector_gamma)
    maps = decode_phase(sim.render_sequence(phase_patterns(seq), 0.0, rng=rng), seq)
    gray = decode_graycode(sim.render_sequence(graycode_patterns(sim.rig.projector.size), 0.0, rng=rng),
                           sim.rig.projector.size)
    both = maps.valid & gray.valid
    assert both.sum() > 0.6 * maps.valid.sum()
    diff = maps.column[both] - gray.column[both]
    # Gray code names the whole projector column (pixel centre at an integer); the phase decoder
    # gives the sub-pixel position inside it: within one column everywhere, within half mostly.
    assert np.max(np.abs(diff)) <= 1.0
    assert np.mean(np.abs(diff) <= 0.5) > 0.95
    # and exactly the same column wherever the phase is not within 3 sigma of a column boundary
    u, std = maps.column[both], maps.coord_std[both]
    clear = 0.5 - np.abs(u - np.round(u)) > 3 * std
    assert clear.mean() > 0.5
    assert np.array_equal(np.round(u[clear]).astype(int), gray.column[both][clear])


def test_pixel_integration_makes_flying_pixels_that_the_triangulator_rejects():
    """With each pixel integrating 3 x 3 rays, pixels on silhouettes and shadow borders mix two
    things and triangulate off the surface; rejecting the border of the decoded region removes them."""
    rig = default_rig().scaled(0.3)
    V, F = sample_object("ring")
    sim = StructuredLightSim(V, F, rig, SimOptics(supersample=3))
    seq = PhaseShiftSequence(rig.projector.size, gamma=2.2)
    maps = decode_phase(sim.render_sequence(phase_patterns(seq), 0.6, rng=np.random.default_rng(0)), seq)
    truth = sim.truth(0.6)
    assert len(truth.subsamples) == 9

    def errors(**kwargs):
        _, P = triangulate(maps, rig, return_map=True, **kwargs)
        good = np.isfinite(P[..., 2]) & truth.hit  # compared with the ray through the pixel centre
        return np.linalg.norm(P[good] - truth.points_cam[good], axis=1)

    raw = errors(min_neighbours=0)
    assert np.sum(raw > 1.0) >= 10  # flying pixels, a millimetre or more off
    kept = errors()
    assert np.sum(kept > 1.0) == 0 and np.sqrt(np.mean(kept ** 2)) < 0.05
    assert len(kept) > 0.95 * len(raw)


def test_defocus_grows_away_from_the_focus_distance():
    """A thin lens focused at 1 m: fine stripes keep their contrast on a board at 1 m and lose it at 2 m."""
    from sim.rigs import flat_board, rig_at
    from sim.structured_light_sim import real_rig_optics

    optics = real_rig_optics(focus_mm=1000.0, aperture_px=4.0)
    assert optics.blur_at(1000.0) == pytest.approx(optics.projector_blur_px)
    assert optics.blur_at(2000.0) == pytest.approx(np.hypot(optics.projector_blur_px, 2.0))
    contrast = {}
    for distance in (1000.0, 2000.0):
        rig = rig_at(distance, 150, camera_size=(320, 256), camera_fov_mm=0.3 * distance,
                     projector_fov_mm=0.45 * distance, distortion=False)
        V, F, _ = flat_board(rig, distance, 0.6 * distance, 0.5 * distance, tilt_deg=0)
        sim = StructuredLightSim(V, F, rig, optics)
        pw, ph = rig.projector.size
        stripes = np.where((np.arange(pw) // 3) % 2 == 0, 255, 0).astype(np.uint8)[None, :].repeat(ph, 0)
        image = sim.expected(stripes, 0.0)
        centre = image[100:156, 100:220]
        contrast[distance] = float(centre.std() / centre.mean())
    assert contrast[1000.0] > 0.3 and contrast[2000.0] < 0.5 * contrast[1000.0]


def test_real_rig_noise_matches_the_recorded_plaque():
    """The real recording's 3.4 grey levels of noise at a mean of about 110 (8 bits)."""
    from sim.structured_light_sim import real_rig_optics

    optics = real_rig_optics(focus_mm=700.0)
    assert 3.0 < float(optics.noise_sigma(110.0)) < 3.8
    assert optics.max_value == 255


def test_rigs_of_every_layout_and_a_printed_chessboard():
    """rig_at puts the projector beside, above or diagonal to the camera (camera frame: x right,
    y down), aimed at the same point; the chessboard's squares are the asked size on the board."""
    from geometry.errors import InputError
    from sim.rigs import LAYOUTS, chessboard_albedo, flat_board, rig_at

    for name, (ex, ey) in LAYOUTS.items():
        rig = rig_at(500.0, 150.0, camera_size=(320, 256), direction=(ex, ey))
        c = rig.projector_center_cam
        along = (c[0] * ex + c[1] * ey) / np.hypot(ex, ey)
        assert along == pytest.approx(150.0, rel=1e-9), name
        assert np.hypot(c[0], c[1]) == pytest.approx(150.0 * np.hypot(1, 0.02), rel=1e-9)
        # both devices see the aim point near their image centres
        aim = np.array([[0.0, 0.0, 500.0]])
        assert np.all(np.abs(rig.projector.project(rig.cam_to_proj(aim))[0] - np.array(rig.projector.size) / 2)
                      < 0.1 * np.array(rig.projector.size))
    above = rig_at(500.0, 150.0, direction=LAYOUTS["above"]).projector_center_cam
    assert above[1] < -140 and abs(above[0]) < 5
    with pytest.raises(InputError, match="direction"):
        rig_at(500.0, 150.0, direction=(0.0, 0.0))
    rig = rig_at(500.0, 150.0, camera_size=(320, 256), camera_fov_mm=275.0, distortion=False)
    V, F, _ = flat_board(rig, 500.0, 300.0, 250.0, tilt_deg=0.0)
    sim = StructuredLightSim(V, F, rig, SimOptics(), albedo=chessboard_albedo(rig, 500.0, 25.0, tilt_deg=0.0))
    truth = sim.truth(0.0)
    row = truth.albedo[128]
    edges = np.flatnonzero(np.diff(row > 0.5))
    # 25 mm squares at 500 mm with a 275 mm wide view of 320 pixels: 29.1 pixels a square
    assert np.allclose(np.diff(edges), 25.0 * 320 / 275.0, atol=1.5)
    assert set(np.round(np.unique(truth.albedo[truth.hit]), 2)) == {0.08, 0.85}
