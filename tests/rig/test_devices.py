"""One contract for every backend of the device Protocols (rig.devices).

Backends: the simulators, the OpenCV camera over an image sequence and over a video file, and the
pygame projector on SDL's dummy (headless) display.
"""
import time

import cv2
import numpy as np
import pytest

from geometry.errors import DeviceError, InputError
from rig.camera_model import default_rig
from rig.devices import Camera, Projector, Turntable, capture_sequence

FRAMES = 5
W, H = 96, 72


def _frames():
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, (H, W), dtype=np.uint8) for _ in range(FRAMES)]


def _sim_camera(tmp_path):
    from sim.samples import sample_object
    from sim.structured_light_sim import SimCamera, SimOptics, SimProjector, StructuredLightSim
    from sim.turntable_sim import SimTurntable

    rig = default_rig().scaled(0.075)
    V, F = sample_object("dome")
    proj = SimProjector(rig.projector.size)
    proj.show(np.full((rig.projector.height, rig.projector.width), 255, np.uint8))
    world = StructuredLightSim(V, F, rig, SimOptics())
    return SimCamera(world, proj, SimTurntable(), rng=np.random.default_rng(1)), None


def _sequence_camera(tmp_path):
    from fabricate.drivers.opencv_camera import OpenCVCamera

    frames = _frames()
    for i, f in enumerate(frames):
        cv2.imwrite(str(tmp_path / f"frame_{i:03d}.png"), f)
    return OpenCVCamera(str(tmp_path / "frame_%03d.png")), frames


def _video_camera(tmp_path):
    from fabricate.drivers.opencv_camera import OpenCVCamera

    frames = _frames()
    path = tmp_path / "capture.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H), isColor=False)
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    for f in frames:
        writer.write(cv2.GaussianBlur(f, (0, 0), 3))  # smooth frames survive JPEG nearly intact
    writer.release()
    return OpenCVCamera(str(path)), [cv2.GaussianBlur(f, (0, 0), 3) for f in frames]


CAMERAS = {"sim": _sim_camera, "image-sequence": _sequence_camera, "video-file": _video_camera}


@pytest.fixture(params=list(CAMERAS))
def camera(request, tmp_path):
    cam, frames = CAMERAS[request.param](tmp_path)
    yield request.param, cam, frames
    cam.close()


def test_camera_contract(camera):
    name, cam, frames = camera
    assert isinstance(cam, Camera)
    w, h = cam.size
    first = cam.capture()
    assert first.shape == (h, w) and first.dtype in (np.uint8, np.uint16)
    cam.set_exposure(15.0)
    with pytest.raises(InputError):
        cam.set_exposure(0)
    second = cam.capture()
    assert second.shape == (h, w)
    if frames is not None:  # recorded captures come back in order, as recorded
        tol = 0 if name == "image-sequence" else 6
        assert np.abs(first.astype(int) - frames[0]).mean() <= tol
        assert np.abs(second.astype(int) - frames[1]).mean() <= tol
        for _ in range(FRAMES - 2):
            cam.capture()
        with pytest.raises(DeviceError, match="no more frames"):
            cam.capture()
    cam.close()
    cam.close()  # harmless
    with pytest.raises(DeviceError):
        cam.capture()


def test_opencv_camera_that_cannot_open(tmp_path):
    from fabricate.drivers.opencv_camera import OpenCVCamera

    with pytest.raises(DeviceError, match="cannot open camera"):
        OpenCVCamera(str(tmp_path / "nothing_%03d.png"))


def _sim_projector(monkeypatch):
    from sim.structured_light_sim import SimProjector

    p = SimProjector((W, H))
    return p, lambda: p.image


def _pygame_projector(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    from fabricate.drivers.pygame_projector import PygameProjector

    p = PygameProjector(0, size=(W, H), settle_s=0.05, fullscreen=False)
    return p, lambda: p.screen_pixels()[..., 0]


def _replay_projector(monkeypatch):
    from fabricate.drivers.replay import ReplayProjector

    return ReplayProjector((W, H)), None  # shows nothing: a recording is being replayed


PROJECTORS = {"sim": _sim_projector, "pygame-dummy": _pygame_projector, "replay": _replay_projector}


@pytest.fixture(params=list(PROJECTORS))
def projector(request, monkeypatch):
    p, shown = PROJECTORS[request.param](monkeypatch)
    yield request.param, p, shown
    p.close()


def test_projector_contract(projector):
    name, p, shown = projector
    assert isinstance(p, Projector)
    assert tuple(p.size) == (W, H)
    img = (np.arange(W * H).reshape(H, W) % 256).astype(np.uint8)
    t0 = time.perf_counter()
    p.show(img)
    if name == "pygame-dummy":
        assert time.perf_counter() - t0 >= 0.05  # the settle delay
    if shown is not None:
        assert np.array_equal(shown(), img)
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., :] = 200
    p.show(rgb)
    if shown is not None:
        assert np.all(shown() == 200)
    with pytest.raises(InputError, match="projector image has shape"):
        p.show(np.zeros((H + 1, W), np.uint8))
    with pytest.raises(InputError, match="uint8"):
        p.show(np.zeros((H, W), np.float32))
    p.close()
    p.close()
    with pytest.raises(DeviceError):
        p.show(img)


def test_pygame_projector_fullscreen_and_bad_display(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    from fabricate.drivers.pygame_projector import PygameProjector

    p = PygameProjector(0, settle_s=0)  # fullscreen at the display's own size
    w, h = p.size
    p.show(np.full((h, w), 77, np.uint8))
    assert np.all(p.screen_pixels() == 77)
    p.close()
    with pytest.raises(DeviceError, match="does not exist"):
        PygameProjector(5)


def test_turntable_contract():
    from fabricate.drivers.replay import ReplayTurntable
    from sim.turntable_sim import SimTurntable

    for table in (SimTurntable(), SimTurntable(angle_error_rad=0.01, rng=np.random.default_rng(2)),
                  ReplayTurntable()):
        assert isinstance(table, Turntable)
        table.move_to(1.25)
        assert table.angle == 1.25
        with pytest.raises(InputError):
            table.move_to(float("nan"))
        table.close()
        table.close()
        with pytest.raises(DeviceError):
            table.move_to(0.0)
    noisy = SimTurntable(angle_error_rad=0.01, rng=np.random.default_rng(2))
    errs = []
    for a in np.linspace(0, 6, 200):
        noisy.move_to(a)
        errs.append(noisy.true_angle - noisy.angle)
    assert 0.008 < np.std(errs) < 0.012  # positioning error as asked


def test_capture_sequence_pairs_patterns_and_frames():
    from sim.samples import sample_object
    from sim.structured_light_sim import SimCamera, SimOptics, SimProjector, StructuredLightSim

    rig = default_rig().scaled(0.075)
    V, F = sample_object("dome")
    world = StructuredLightSim(V, F, rig, SimOptics(read_noise_e=0.0, signal_electrons=9000.0))
    proj = SimProjector(rig.projector.size)
    cam = SimCamera(world, proj, rng=np.random.default_rng(0))
    ph, pw = rig.projector.height, rig.projector.width
    patterns = np.stack([np.full((ph, pw), v, np.uint8) for v in (0, 255, 128)])
    seen = []
    frames = capture_sequence(cam, proj, patterns, progress=lambda f, m: seen.append(f))
    assert frames.shape == (3, rig.camera.height, rig.camera.width) and seen == pytest.approx([1 / 3, 2 / 3, 1])
    lit = world.truth(0.0).lit
    assert frames[1][lit].mean() > frames[2][lit].mean() > frames[0][lit].mean()
    with pytest.raises(InputError):
        capture_sequence(cam, proj, np.zeros((0, ph, pw), np.uint8))
