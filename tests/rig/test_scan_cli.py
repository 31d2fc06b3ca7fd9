"""`rig scan` and rig.scanning.scan_job on the simulator: files, frames, figures and bad input."""
import json

import numpy as np
import open3d as o3d
import pytest

from geometry.errors import DeviceError, InputError
from rig.camera_model import default_rig
from rig.cli import main
from rig.scanning import scan_job
from sim.samples import sample_object

SCALE = 0.25  # 320 x 256 camera: enough points to check frames and coverage, fast


def _distance_to_mesh(V, F, P):
    from geometry.mesh_distance import distance_to_mesh

    return distance_to_mesh(V, F, P)


def _read_cloud(path):
    pc = o3d.io.read_point_cloud(str(path))
    return np.asarray(pc.points), np.asarray(pc.normals), np.asarray(pc.colors)


def test_rig_scan_sim_writes_clouds_in_the_mesh_frame(tmp_path, capsys):
    job = tmp_path / "job"
    code = main(["scan", "--sim", "--object", "sample:ring", "--views", "6", "--out", str(job),
                 "--camera-scale", str(SCALE), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert len(summary["views"]) == 6 and summary["points_total"] > 20000
    on_disk = json.loads((job / "scan.json").read_text())
    assert on_disk["points_total"] == summary["points_total"]
    V, F = sample_object("ring")
    clouds = []
    for k, view in enumerate(summary["views"]):
        folder = job / "views" / f"{k:02d}"
        P, N, C = _read_cloud(folder / "cloud.ply")
        assert len(P) == view["points"] and N.shape == P.shape and C.shape == P.shape
        # the points lie on the object mesh, in its own coordinates (independent check of the frames)
        d = _distance_to_mesh(V, F, P)
        assert np.sqrt(np.mean(d ** 2)) < 0.05 and np.percentile(d, 99.9) < 0.3
        pose = json.loads((folder / "pose.json").read_text())
        assert pose["angle_deg"] == pytest.approx(60.0 * k)
        # normals face the camera, whose centre pose.json gives in the same frame
        cam = np.array(pose["camera_center_obj"])
        assert np.mean(np.einsum("ij,ij->i", N, cam - P) > 0) > 0.99
        maps = np.load(folder / "maps.npz")
        assert maps["valid"].sum() >= view["points"] and maps["column"].shape == (256, 320)
        assert 0 < view["valid_fraction"] < 1 and view["phase_noise_rad"] > 0
        assert set(view["timings_s"]) == {"capture", "decode", "triangulate", "write"}
        clouds.append(P)
    # six views cover most of the ring (all but the parts facing the table; at this low resolution
    # the one-pixel border the triangulator drops against flying pixels is over a millimetre wide)
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    samples = V[rng.choice(len(V), 4000, replace=False)]
    dist, _ = cKDTree(np.concatenate(clouds)).query(samples)
    assert np.mean(dist < 2.0) > 0.7
    assert not list(tmp_path.glob(".job.scan-*"))  # the staging folder is gone


def test_scan_refuses_to_overwrite_and_bad_arguments(tmp_path, capsys):
    job = tmp_path / "job"
    assert main(["scan", "--sim", "--object", "sample:dome", "--views", "1", "--out", str(job),
                 "--camera-scale", "0.1"]) == 0
    capsys.readouterr()
    assert main(["scan", "--sim", "--object", "sample:dome", "--views", "1", "--out", str(job)]) == 3
    assert "already has a scan" in capsys.readouterr().err
    assert main(["scan", "--sim", "--object", str(tmp_path / "missing.ply"), "--views", "2",
                 "--out", str(tmp_path / "j2")]) == 3
    err = capsys.readouterr().err
    assert "missing.ply" in err and "not found" in err
    assert main(["scan", "--sim", "--object", "sample:ring", "--views", "0", "--out", str(tmp_path / "j3")]) == 3
    assert "views" in capsys.readouterr().err
    assert main(["scan", "--sim", "--views", "2", "--out", str(tmp_path / "j4")]) == 3
    assert "--object" in capsys.readouterr().err
    assert main(["scan", "--sim", "--object", "sample:teapot", "--out", str(tmp_path / "j5")]) == 3
    assert "unknown sample" in capsys.readouterr().err
    big = tmp_path / "big.obj"
    big.write_text("v 0 0 0\nv 1000 0 0\nv 0 1000 0\nv 0 0 1000\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    assert main(["scan", "--sim", "--object", str(big), "--out", str(tmp_path / "j6")]) == 3
    assert "--fit" in capsys.readouterr().err
    assert not (tmp_path / "j6").exists()


def test_failed_scan_leaves_no_half_scan(tmp_path, monkeypatch, capsys):
    import rig.scanning as scanning

    real = scanning._scan_view
    calls = []

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise InputError("simulated failure in view 2")
        return real(*args, **kwargs)

    monkeypatch.setattr(scanning, "_scan_view", failing)
    job = tmp_path / "job"
    assert main(["scan", "--sim", "--object", "sample:ring", "--views", "3", "--out", str(job),
                 "--camera-scale", "0.1"]) == 3
    assert not (job / "views").exists() and not (job / "scan.json").exists()
    assert not list(tmp_path.glob(".job.scan-*"))


def test_scan_job_with_handed_in_devices_and_calibration(tmp_path):
    """The station's path: real-device mode with devices handed in (here simulators) and a calibration."""
    from sim.structured_light_sim import SimCamera, SimOptics, SimProjector, StructuredLightSim
    from sim.turntable_sim import SimTurntable

    rig = default_rig().scaled(SCALE)
    V, F = sample_object("vase")
    world = StructuredLightSim(V, F, rig, SimOptics())
    projector, turntable = SimProjector(rig.projector.size), SimTurntable()
    camera = SimCamera(world, projector, turntable, rng=np.random.default_rng(3))
    with pytest.raises(InputError, match="no calibration"):
        scan_job(tmp_path / "a", views=2, sim=False, devices=(camera, projector, turntable))
    summary = scan_job(tmp_path / "b", views=2, calibration=rig, sim=False,
                       devices={"camera": camera, "projector": projector, "turntable": turntable}, save_maps=False)
    # the gamma is measured first (9 grey frames at angle 0), then 2 views of 12 images
    assert summary["views"][1]["points"] > 3000 and turntable.moves == 3 and projector.shown == 9 + 24
    assert summary["gamma_measured"] and abs(summary["gamma"] - world.optics.projector_gamma) < 0.02
    P, _, _ = _read_cloud(tmp_path / "b" / "views" / "01" / "cloud.ply")
    assert np.sqrt(np.mean(_distance_to_mesh(V, F, P) ** 2)) < 0.06
    with pytest.raises(DeviceError, match="turntable"):
        scan_job(tmp_path / "c", views=2, calibration=rig, sim=False, devices=(camera, projector, None))
    with pytest.raises(InputError, match="calibration is for"):
        scan_job(tmp_path / "d", views=1, calibration=default_rig(), sim=False, devices=(camera, projector, None))


def test_sim_scan_with_calibration_file_and_exposure_fusion(tmp_path):
    from rig.calibration import calibration_document, save_calibration

    rig = default_rig().scaled(SCALE)
    cal = save_calibration(tmp_path / "calibration.json", calibration_document(
        camera=rig.camera, projector=rig.projector, R_proj_from_cam=rig.R_proj_from_cam,
        t_proj_from_cam=rig.t_proj_from_cam, turntable_axis_point_cam=rig.turntable_axis_point_cam,
        turntable_axis_dir_cam=rig.turntable_axis_dir_cam, rms={}))
    # the simulated camera follows the calibration's image size (320 x 256 here)
    summary = scan_job(tmp_path / "job", "sample:dome", views=1, calibration=cal, sim=True,
                       rng=np.random.default_rng(5), exposures=[8.0, 30.0], save_maps=False)
    assert summary["images_per_view"] == 24
    assert summary["views"][0]["points"] > 3000 and summary["truth_rms_mm"] < 0.06
    with pytest.raises(InputError, match="calibration is for"):
        scan_job(tmp_path / "bad", "sample:dome", views=1, calibration=_odd_rig(), sim=True)


def _odd_rig():
    r = default_rig()
    from rig.camera_model import PinholeModel, RigGeometry
    odd = PinholeModel(r.projector.K, r.projector.dist, (1024, 768))
    return RigGeometry(r.camera, odd, r.R_proj_from_cam, r.t_proj_from_cam)


def test_twelve_bit_camera_saturation_is_seen(tmp_path):
    from sim.structured_light_sim import SimOptics

    fine = scan_job(tmp_path / "a", "sample:dome", views=1, camera_scale=0.15, optics=SimOptics(bits=12),
                    rng=np.random.default_rng(1), save_maps=False)
    assert fine["views"][0]["saturated_pixels"] == 0 and fine["views"][0]["points"] > 1000
    hot = scan_job(tmp_path / "b", "sample:dome", views=1, camera_scale=0.15, gamma=2.2,
                   optics=SimOptics(bits=12, signal_electrons=30000.0), rng=np.random.default_rng(1), save_maps=False)
    assert hot["views"][0]["saturated_pixels"] > 100  # 4095 is the 12-bit camera's ceiling, not 65535
    assert hot["views"][0]["points"] < fine["views"][0]["points"]


def test_scan_with_rows_checks_every_point(tmp_path):
    summary = scan_job(tmp_path / "job", "sample:vase", views=1, camera_scale=0.2, rows=True,
                       rng=np.random.default_rng(2))
    view = summary["views"][0]
    assert summary["images_per_view"] == 24 and view["points"] > 2000
    assert view["rejected"]["row_disagrees"] <= 0.001 * view["points"]
    maps = np.load(tmp_path / "job" / "views" / "00" / "maps.npz")
    assert "row" in maps and np.isfinite(maps["row"][maps["valid"]]).all()
    assert summary["truth_rms_mm"] < 0.06
    rays = scan_job(tmp_path / "rays", "sample:vase", views=1, camera_scale=0.2, rows=True, triangulation="ray",
                    rng=np.random.default_rng(2), save_maps=False)
    # the rows carry little depth (nearly along the epipolar lines) and add their noise: still close
    assert rays["views"][0]["points"] > 2000 and rays["truth_rms_mm"] < 0.1
    with pytest.raises(InputError, match="needs rows"):
        scan_job(tmp_path / "x", "sample:vase", views=1, triangulation="ray")


def test_real_devices_from_the_station_configuration(tmp_path, monkeypatch, capsys):
    """Without --sim: the OpenCV camera (replaying recorded captures), the pygame projector on SDL's
    dummy display and the Modbus turntable of the station I/O emulator, all named in the station
    configuration, with a calibration file."""
    import cv2

    from rig.calibration import calibration_document, save_calibration
    from rig.camera_model import PinholeModel, RigGeometry
    from rig.config import DEFAULT_PATH
    from rig.patterns import PhaseShiftSequence, default_periods, phase_patterns
    from sim.modbus_station import ModbusStationEmulator
    from sim.structured_light_sim import SimCamera, SimOptics, SimProjector, StructuredLightSim
    from sim.turntable_sim import SimTurntable

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    base = default_rig().scaled(0.2)
    # the dummy display is 1024 x 768: a projector of that size, aimed like the default one
    proj = PinholeModel(np.array([[1400.0, 0, 511.5], [0, 1400.0, 383.5], [0, 0, 1]]), base.projector.dist, (1024, 768))
    rig = RigGeometry(base.camera, proj, base.R_proj_from_cam, base.t_proj_from_cam,
                      base.turntable_axis_point_cam, base.turntable_axis_dir_cam)
    # record what the camera would see, in the order the scan captures it
    V, F = sample_object("vase")
    world = StructuredLightSim(V, F, rig, SimOptics())
    sim_proj, table = SimProjector(proj.size), SimTurntable()
    cam = SimCamera(world, sim_proj, table, rng=np.random.default_rng(4))
    seq = PhaseShiftSequence(proj.size, column_periods=default_periods(1024), gamma=2.2)
    frame = 0
    views = 2
    for k in range(views):
        table.move_to(2 * np.pi * k / views)
        for pattern in phase_patterns(seq):
            sim_proj.show(pattern)
            cv2.imwrite(str(tmp_path / f"frame_{frame:03d}.png"), cam.capture())
            frame += 1
    cal = save_calibration(tmp_path / "calibration.json", calibration_document(
        camera=rig.camera, projector=rig.projector, R_proj_from_cam=rig.R_proj_from_cam,
        t_proj_from_cam=rig.t_proj_from_cam, turntable_axis_point_cam=rig.turntable_axis_point_cam,
        turntable_axis_dir_cam=rig.turntable_axis_dir_cam, rms={}))
    with ModbusStationEmulator(time_scale=100.0) as station:
        address = station.start()
        text = DEFAULT_PATH.read_text()
        text = text.replace('camera = "0"', f'camera = "{tmp_path / "frame_%03d.png"}"')
        text = text.replace("projector_display = 1", "projector_display = 0")
        text = text.replace('modbus_host = "192.168.1.50:502"', f'modbus_host = "{address}"')
        text = text.replace('file = "calibration.json"', f'file = "{cal}"')
        config = tmp_path / "station.toml"
        config.write_text(text)
        job = tmp_path / "job"
        code = main(["scan", "--config", str(config), "--views", str(views), "--out", str(job), "--gamma", "2.2",
                     "--settle", "0", "--json"])
        assert code == 0, capsys.readouterr().err
        summary = json.loads(capsys.readouterr().out)
        assert abs(station.angle_deg - 180.0) < 0.1  # the turntable went to the second view
    assert not summary["sim"] and len(summary["views"]) == views
    for k in range(views):
        P, _, _ = _read_cloud(job / "views" / f"{k:02d}" / "cloud.ply")
        assert len(P) > 2000
        assert np.sqrt(np.mean(_distance_to_mesh(V, F, P) ** 2)) < 0.06
    # the camera, a replay, runs out of frames on a third view: a device error, not a traceback
    with ModbusStationEmulator(time_scale=100.0) as station:
        config.write_text(text.replace(address, station.start()))
        assert main(["scan", "--config", str(config), "--views", "3", "--out", str(tmp_path / "j2"),
                     "--gamma", "2.2", "--settle", "0"]) == 4
        assert "no more frames" in capsys.readouterr().err


def test_graycode_scan_for_interoperability(tmp_path, capsys):
    job = tmp_path / "job"
    assert main(["scan", "--sim", "--object", "sample:vase", "--views", "1", "--out", str(job), "--camera-scale", "0.2",
                 "--patterns", "graycode", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    view = summary["views"][0]
    assert summary["images_per_view"] == 44 and view["phase_noise_rad"] is None and view["points"] > 2000
    # whole projector pixels: about 0.29 px of quantisation, a few tenths of a millimetre
    assert 0.05 < summary["truth_rms_mm"] < 0.4
    # scan.json as written says which axis carried the depth: the column, with the projector beside
    # the camera, at about z^2 / (f_p b_x) mm a column; a row is worth many times more depth
    written = json.loads((job / "scan.json").read_text())["views"][0]["depth_axis"]
    assert written["carried_by"] == "column" and written["weights"]["column"] > 0.9
    assert written["weights"]["column"] + written["weights"]["row"] == pytest.approx(1.0, abs=1e-3)
    rig = default_rig()
    z = view["depth_mm"][1]
    rule = z * z / (rig.projector.K[0, 0] * abs(rig.projector_center_cam[0]))
    assert 0.7 * rule < written["mm_per_px"]["column"] < 1.4 * rule
    assert written["mm_per_px"]["row"] > 5 * written["mm_per_px"]["column"]
    assert 0 < written["predicted_std_mm"] < written["mm_per_px"]["column"]
    with pytest.raises(InputError, match="exposure fusion"):
        scan_job(tmp_path / "x", "sample:vase", views=1, patterns="graycode", exposures=[5, 20])


def test_recorded_capture_replays_to_the_same_clouds(tmp_path, capsys):
    from rig.calibration import calibration_document, save_calibration

    rig = default_rig().scaled(0.15)
    cal = save_calibration(tmp_path / "calibration.json", calibration_document(
        camera=rig.camera, projector=rig.projector, R_proj_from_cam=rig.R_proj_from_cam,
        t_proj_from_cam=rig.t_proj_from_cam, turntable_axis_point_cam=rig.turntable_axis_point_cam,
        turntable_axis_dir_cam=rig.turntable_axis_dir_cam, rms={}))
    rec = tmp_path / "recording"
    assert main(["scan", "--sim", "--object", "sample:ring", "--views", "2", "--calibration", str(cal),
                 "--out", str(tmp_path / "a"), "--save-captures", str(rec)]) == 0
    capsys.readouterr()
    assert len(list(rec.glob("frame_*.png"))) == 9 + 2 * 12  # gamma frames, then 12 per view
    assert main(["scan", "--captures", str(rec / "frame_%04d.png"), "--calibration", str(cal), "--views", "2",
                 "--out", str(tmp_path / "b"), "--json"]) == 0
    replay = json.loads(capsys.readouterr().out)
    assert not replay["sim"] and replay["gamma_measured"]
    for k in range(2):
        Pa, Na, _ = _read_cloud(tmp_path / "a" / "views" / f"{k:02d}" / "cloud.ply")
        Pb, Nb, _ = _read_cloud(tmp_path / "b" / "views" / f"{k:02d}" / "cloud.ply")
        assert np.array_equal(Pa, Pb) and np.array_equal(Na, Nb)
    assert main(["scan", "--captures", str(rec / "frame_%04d.png"), "--views", "2",
                 "--out", str(tmp_path / "c")]) == 3
    assert "--calibration" in capsys.readouterr().err


def _calibration_file(path, rig):
    from rig.calibration import calibration_document, save_calibration

    return save_calibration(path, calibration_document(
        camera=rig.camera, projector=rig.projector, R_proj_from_cam=rig.R_proj_from_cam,
        t_proj_from_cam=rig.t_proj_from_cam, turntable_axis_point_cam=None, turntable_axis_dir_cam=None, rms={}))


def test_recordings_without_gamma_frames_or_rows_and_their_errors(tmp_path, capsys):
    """Recordings made by other tools: no gamma frames, Gray code without rows, a calibration
    without a turntable axis (the cloud stays in the camera frame), and what is refused."""
    import cv2

    rig = default_rig().scaled(0.15)
    cal = _calibration_file(tmp_path / "calibration.json", rig)
    phase = tmp_path / "phase"
    assert main(["scan", "--sim", "--object", "sample:vase", "--views", "1", "--camera-scale", "0.15", "--gamma", "2.2",
                 "--out", str(tmp_path / "a"), "--save-captures", str(phase), "--json"]) == 0
    made = json.loads(capsys.readouterr().out)
    assert len(list(phase.glob("frame_*.png"))) == 12  # no gamma frames were shown
    assert main(["scan", "--captures", str(phase / "frame_%04d.png"), "--calibration", str(cal), "--views", "1",
                 "--out", str(tmp_path / "b"), "--json"]) == 0
    replay = json.loads(capsys.readouterr().out)
    assert replay["frame"] == "camera" and not replay["gamma_measured"] and "fringes" in replay["gamma_note"]
    assert replay["views"][0]["points"] == made["views"][0]["points"]
    pose = json.loads((tmp_path / "b" / "views" / "00" / "pose.json").read_text())
    assert pose["frame"] == "camera" and pose["camera_center_obj"] == [0.0, 0.0, 0.0]
    # Gray code without rows (22 + 2 images for a 1280-pixel-wide projector)
    gray = tmp_path / "gray"
    assert main(["scan", "--sim", "--object", "sample:vase", "--views", "1", "--camera-scale", "0.15",
                 "--sequence", "graycode-columns", "--out", str(tmp_path / "c"), "--save-captures", str(gray)]) == 0
    capsys.readouterr()
    assert len(list(gray.glob("frame_*.png"))) == 2 * 11 + 2
    assert main(["scan", "--captures", str(gray), "--sequence", "graycode-columns", "--calibration", str(cal),
                 "--views", "1", "--out", str(tmp_path / "d"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["views"][0]["points"] > 1500
    # the wrong length: one image short, named with the expected count and order
    (gray / "frame_0023.png").unlink()
    assert main(["scan", "--captures", str(gray / "frame_%04d.png"), "--sequence", "graycode-columns",
                 "--calibration", str(cal), "--views", "1", "--out", str(tmp_path / "e")]) == 3
    err = capsys.readouterr().err
    assert "23 images" in err and "24" in err and "white and black" in err
    assert not (tmp_path / "e").exists()
    # a calibration whose projector is narrower than the decoded columns, with the same bit count
    # (11): a camera looking straight into a 1280-pixel projector records its patterns themselves
    from rig.camera_model import PinholeModel, RigGeometry
    from rig.graycode import graycode_patterns

    flat = tmp_path / "straight"
    flat.mkdir()
    pats = graycode_patterns((1280, 16))
    for i, image in enumerate(np.concatenate([pats[:22], pats[-2:]])):
        cv2.imwrite(str(flat / f"{i:02d}.png"), (image * 0.8 + 20).astype(np.uint8))
    base = default_rig()
    camera = PinholeModel(base.camera.K, base.camera.dist, (1280, 16))
    narrow_cal = _calibration_file(tmp_path / "narrow.json", RigGeometry(
        camera, PinholeModel(base.projector.K, base.projector.dist, (1100, 800)), base.R_proj_from_cam,
        base.t_proj_from_cam, None, None))
    assert main(["scan", "--captures", str(flat), "--sequence", "graycode-columns",
                 "--calibration", str(narrow_cal), "--views", "1", "--out", str(tmp_path / "f")]) == 3
    err = capsys.readouterr().err
    assert "1100x800-pixel projector" in err and "narrow.json" in err and "14.1%" in err
    # a missing recording
    assert main(["scan", "--captures", str(tmp_path / "nowhere" / "f_%03d.png"), "--calibration", str(cal),
                 "--views", "1", "--out", str(tmp_path / "g")]) == 3
    assert "no images found" in capsys.readouterr().err


def test_scan_with_the_projector_above_says_the_row_carried_the_depth(tmp_path):
    """A chessboard scanned with the projector above the camera (OpenCV's Gray code with rows): the
    scan.json written says the row carried the depth, at about z^2 / (f_p b_y) mm a row, and the
    board's decoded pixels nearly all became points, flat to a fraction of a row's depth."""
    import cv2

    from sim.rigs import LAYOUTS, chessboard_albedo, flat_board, rig_at
    from sim.structured_light_sim import SimCamera, SimProjector, StructuredLightSim, real_rig_optics

    rig = rig_at(500.0, 150.0, camera_size=(320, 256), camera_fov_mm=275.0, projector_fov_mm=400.0,
                 direction=LAYOUTS["above"])
    V, F, plane = flat_board(rig, 500.0, 300.0, 250.0, tilt_deg=20.0)
    world = StructuredLightSim(V, F, rig, real_rig_optics(focus_mm=500.0, aperture_px=3.0),
                               albedo=chessboard_albedo(rig, 500.0, 25.0, tilt_deg=20.0))
    projector = SimProjector(rig.projector.size)
    camera = SimCamera(world, projector, None, rng=np.random.default_rng(4))
    scan_job(tmp_path / "job", views=1, calibration=rig, sim=False, devices=(camera, projector, None),
             patterns="graycode", save_maps=False)
    view = json.loads((tmp_path / "job" / "scan.json").read_text())["views"][0]
    depth = view["depth_axis"]
    assert depth["carried_by"] in ("row", "both") and depth["weights"]["row"] > 0.5
    z = view["depth_mm"][1]
    rule = z * z / (rig.projector.K[1, 1] * abs(rig.projector_center_cam[1]))
    assert 0.7 * rule < depth["mm_per_px"]["row"] < 1.4 * rule
    assert depth["mm_per_px"]["column"] > 10 * depth["mm_per_px"]["row"]
    decoded = view["pixels"]["point"] + sum(view["pixels"][k] for k in
                                            ("no_solution", "row_disagrees", "outliers", "no_normal", "border_step"))
    assert view["points"] >= 0.95 * decoded
    P, _, _ = _read_cloud(tmp_path / "job" / "views" / "00" / "cloud.ply")
    off = P @ plane[:3] - plane[3]
    assert np.sqrt(np.mean((off - off.mean()) ** 2)) < 0.5 * depth["mm_per_px"]["row"]
    quality = cv2.imread(str(tmp_path / "job" / "views" / "00" / "quality.png"))
    assert quality.shape[:2] == (256, 320)
