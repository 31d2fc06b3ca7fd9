"""Calibration against the simulator's truth, the local homographies, the boards and the CALIB file.

The strict figures of the issue (focal lengths within 0.1%, principal points within 1 px, projector
pose within 0.05 mm and 0.01 degree, turntable axis within 0.05 degree) hold at full resolution,
which ``bench/calibrate.py`` checks; here the camera renders at half size to keep the suite fast,
and the bounds are those the half-size camera supports.
"""
import json

import cv2
import numpy as np
import pytest

from geometry.errors import InputError
from rig.board import Board, detect_board, parse_corners
from rig.calibrating import local_homography_corners, truth_errors
from rig.calibration import (export_filestorage, load_calibration, read_calibration, read_filestorage,
                             save_calibration)
from rig.camera_model import RigGeometry, default_rig
from sim.board_sim import BoardSim, board_on_turntable, board_pose_facing
from sim.calibration_bench import calibrate_sim


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("calib") / "calibration.json"
    result = calibrate_sim(out, rng=np.random.default_rng(11), camera_scale=0.5)
    return out, result


# -- boards ----------------------------------------------------------------------------------------
def test_board_object_points_and_texture():
    board = Board("chessboard", (9, 7), 15.0)
    pts = board.object_points()
    assert pts.shape == (63, 3)
    assert np.allclose(pts[1] - pts[0], [15, 0, 0]) and np.allclose(pts[9] - pts[0], [0, 15, 0])
    image, ppm = board.texture(4.0)
    assert image.shape == (8 * 60, 10 * 60) and ppm == 4.0
    assert image[0, 0] == 0 and image[0, 60] == 255 and image[60, 60] == 0  # first square black
    assert parse_corners("9x7") == (9, 7)
    with pytest.raises(InputError, match="COLSxROWS"):
        parse_corners("9by7")
    with pytest.raises(InputError, match="unknown board kind"):
        Board("circles", (9, 7), 15.0)


def test_charuco_ids_match_opencv_board():
    board = Board("charuco", (9, 7), 15.0)
    cv_board = board.charuco()
    # OpenCV's board origin is the outer corner; ours is the first inner corner.
    assert np.allclose(cv_board.getChessboardCorners() - [15, 15, 0], board.object_points())
    image, ppm = board.texture(8.0)
    det = detect_board(image, board)
    assert det is not None and len(det.ids) == 63
    expected = (det.object_points[:, :2] + 15.0) * ppm - 0.5
    assert np.abs(det.corners - expected).max() < 0.05


@pytest.mark.parametrize("kind, bound", [("chessboard", 0.08), ("charuco", 0.1)])
def test_detection_accuracy_on_rendered_board(kind, bound):
    rig = default_rig().scaled(0.5)
    board = Board(kind, (9, 7), 15.0)
    sim = BoardSim(rig, board)
    R, t = board_pose_facing(rig, board, distance=400.0, tilt_x=0.3, tilt_y=-0.25, spin=0.1)
    view = sim.truth(R, t)
    image = sim.render(view, np.full((800, 1280), 255, np.uint8), rng=np.random.default_rng(0))
    det = detect_board(image, board)
    assert det is not None and len(det.ids) == 63
    err = det.corners - view.corners_cam[det.ids]
    assert np.sqrt(np.mean(np.sum(err ** 2, axis=1))) < bound
    assert detect_board(np.full_like(image, 128), board) is None


def test_chessboard_order_is_canonical_when_turned_over():
    rig = default_rig().scaled(0.5)
    board = Board("chessboard", (9, 7), 15.0)
    sim = BoardSim(rig, board)
    white = np.full((800, 1280), 255, np.uint8)
    firsts = []
    for spin in (0.0, np.pi):  # the same board turned by 180 degrees looks the same
        R, t = board_pose_facing(rig, board, distance=400.0, tilt_x=0.2, spin=spin)
        det = detect_board(sim.render(sim.truth(R, t), white, rng=np.random.default_rng(1)), board)
        firsts.append(det.corners[0])
        assert det.corners[0] @ [1, 1] < det.corners[-1] @ [1, 1]
    assert np.linalg.norm(firsts[0] - firsts[1]) < 2.0


# -- local homographies ------------------------------------------------------------------------------
def _homography_maps(H, shape, rng, outliers=0.0, holes=0.0):
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    pts = np.stack([xx.ravel(), yy.ravel()], 1).reshape(-1, 1, 2)
    proj = cv2.perspectiveTransform(pts, H).reshape(h, w, 2)
    column, row = np.rint(proj[..., 0]).astype(np.int32), np.rint(proj[..., 1]).astype(np.int32)
    bad = rng.random((h, w)) < outliers
    column[bad] = rng.integers(0, 1000, bad.sum())
    valid = rng.random((h, w)) >= holes
    return column, row, valid


def test_local_homography_recovers_corners_despite_outliers_and_holes():
    rng = np.random.default_rng(3)
    H = np.array([[1.2, 0.1, 30.0], [-0.05, 1.1, 12.0], [1e-4, -2e-4, 1.0]])
    column, row, valid = _homography_maps(H, (200, 240), rng, outliers=0.15, holes=0.4)
    corners = rng.uniform(40, 160, size=(20, 2))
    proj, support, fit_rms, reasons = local_homography_corners(corners, column, row, valid, half_window=10,
                                                               min_points=30, discrete=True)
    truth = cv2.perspectiveTransform(corners.reshape(-1, 1, 2), H).reshape(-1, 2)
    assert all(r is None for r in reasons)
    assert np.abs(proj - truth).max() < 0.08  # integer codes: quantised to 1 px, fitted to ~0.05
    assert (support > 0.4 * 441 * 0.6).all() and (fit_rms < 0.5).all()


def test_local_homography_reports_corners_without_support():
    rng = np.random.default_rng(4)
    H = np.eye(3)
    column, row, valid = _homography_maps(H, (100, 100), rng)
    valid[:, :60] = False  # the projector does not reach the left part
    corners = np.array([[30.0, 50.0], [80.0, 50.0], [3.0, 50.0]])
    proj, support, fit_rms, reasons = local_homography_corners(corners, column, row, valid, half_window=8,
                                                               min_points=40, discrete=True)
    assert np.isnan(proj[0]).all() and "decoded pixels" in reasons[0]
    assert reasons[1] is None and np.abs(proj[1] - [80, 50]).max() < 0.05
    assert np.isnan(proj[2]).all() and "leaves the image" in reasons[2]


# -- the simulated calibration ----------------------------------------------------------------------
def test_sim_calibration_matches_truth(sim_run):
    _, out = sim_run
    err = out["truth_errors"]
    for dev in ("camera", "projector"):
        assert abs(err[dev]["fx_rel"]) < 1e-3 and abs(err[dev]["fy_rel"]) < 1e-3, err
        assert abs(err[dev]["cx_px"]) < 1.0 and abs(err[dev]["cy_px"]) < 1.0, err
    # Half-size camera: about four times the full-size bounds (0.05 mm, 0.01 degree).
    assert err["projector_translation_mm"] < 0.4, err
    assert err["projector_rotation_deg"] < 0.04, err
    assert err["turntable_axis_deg"] < 0.05, err
    assert err["turntable_axis_offset_mm"] < 0.5 and abs(err["turntable_height_mm"]) < 0.5, err
    assert out["camera_rms"] < 0.15 and out["projector_rms"] < 0.2 and out["stereo_rms"] < 0.2
    assert out["poses"] == 10 and out["corners"] >= 600


def test_sim_turntable_angles_and_direction(sim_run):
    _, out = sim_run
    tt = out["turntable"]
    assert tt["axis_points_up"]
    assert np.allclose(tt["angles_deg"], [-40, -20, 0, 20, 40], atol=0.03)


def test_calibration_file_roundtrip(sim_run, tmp_path):
    path, out = sim_run
    doc = read_calibration(path)
    assert doc["rms"]["stereo"] == pytest.approx(out["stereo_rms"])
    rig = load_calibration(path)
    assert isinstance(rig, RigGeometry)
    assert np.allclose(rig.camera.K, out["camera"]["K"])
    assert np.allclose(rig.turntable_axis_dir_cam, out["turntable"]["axis_dir_cam"])
    assert RigGeometry.from_json(doc).projector.size == (1280, 800)
    # OpenCV FileStorage export, read back by OpenCV.
    for suffix in (".yml", ".xml"):
        fs_path = export_filestorage(doc, tmp_path / f"calib{suffix}")
        back = read_filestorage(fs_path)
        assert np.allclose(back["camera_matrix"], rig.camera.K)
        assert np.allclose(back["T"].ravel(), rig.t_proj_from_cam)
        assert back["projector_size"] == (1280, 800)
        assert back["stereo_rms"] == pytest.approx(out["stereo_rms"])
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def test_calibration_file_errors(sim_run, tmp_path):
    path, _ = sim_run
    with pytest.raises(InputError, match="not found"):
        load_calibration(tmp_path / "missing.json")
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_calibration(broken)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"hello": 1}))
    with pytest.raises(InputError, match="not a Leafweave calibration"):
        load_calibration(other)
    doc = read_calibration(path)
    doc["turntable_axis_point_cam"] = None
    doc["turntable_axis_dir_cam"] = None
    no_tt = save_calibration(tmp_path / "no_tt.json", doc)
    with pytest.raises(InputError, match="no turntable axis"):
        load_calibration(no_tt, require_turntable=True)
    rig = load_calibration(no_tt)
    assert rig.camera.size == (640, 512) and not rig.has_turntable
    with pytest.raises(InputError, match="no turntable axis"):
        rig.cam_from_turntable(0.0)


def test_truth_errors_of_the_truth_are_zero():
    rig = default_rig()
    err = truth_errors(rig, rig)
    assert err["projector_rotation_deg"] < 1e-6 and err["projector_translation_mm"] < 1e-9
    assert err["turntable_axis_deg"] < 1e-6 and err["turntable_axis_offset_mm"] < 1e-9


def test_board_on_turntable_touches_the_table():
    rig = default_rig()
    board = Board("chessboard", (9, 7), 15.0)
    for angle in (0.0, 0.7):
        R, t = board_on_turntable(rig, board, angle)
        x0, y0, x1, y1 = board.plate
        plate = np.array([[x0, y1, 0], [x1, y1, 0]]) @ R.T + t
        heights = (plate - rig.turntable_axis_point_cam) @ rig.turntable_axis_dir_cam
        assert np.allclose(heights, 0, atol=1e-9)
        # Facing the camera at angle 0: the board's normal (z, into the board) points away from it.
        if angle == 0.0:
            assert R[:, 2] @ t > 0


def test_scan_with_recovered_calibration_as_accurate_as_with_truth(sim_run, tmp_path):
    """The merged clouds (object frame, so the turntable axis counts) of a simulated scan lie as close
    to the object's surface with the recovered calibration as with the true one (within 10%)."""
    import open3d as o3d

    from rig.scanning import scan_job
    from sim.scan_rig import load_object

    path, _ = sim_run
    obj = "sample:vase"
    from geometry.mesh_distance import distance_to_mesh

    V, F = load_object(obj)
    rms = {}
    for name, cal in (("truth", None), ("recovered", str(path))):
        job = tmp_path / name
        summary = scan_job(job, obj, views=2, calibration=cal, sim=True, rng=np.random.default_rng(2),
                           camera_scale=0.5 if cal is None else None, save_maps=False)
        clouds = [np.asarray(o3d.io.read_point_cloud(str(ply)).points) for ply in sorted(job.glob("views/*/cloud.ply"))]
        d = [distance_to_mesh(V * summary["object_scale"], F, P) for P in clouds]
        rms[name] = float(np.sqrt(np.mean(np.concatenate(d).astype(float) ** 2)))
    assert rms["truth"] < 0.1
    assert rms["recovered"] <= 1.1 * rms["truth"], rms
