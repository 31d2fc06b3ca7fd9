"""``rig calibrate`` on simulated captures written to disk in the real captures' layout.

The layout is the one of the issue's real captures: one folder per board pose, ``graycode_00.png
...`` sorted by name, OpenCV's GrayCodePattern order (pattern and inverse per bit, columns then rows)
then white and black. The images are small (640x512 camera, 640x400 projector) to keep this fast.
"""
import json
import shutil

import cv2
import numpy as np
import pytest

from geometry.errors import InputError
from rig.board import Board
from rig.calibrating import calibrate_captures, truth_errors
from rig.calibration import load_calibration, read_filestorage
from rig.camera_model import RigGeometry, default_rig
from rig.cli import main
from sim.board_sim import simulate_calibration_captures


def small_rig() -> RigGeometry:
    r = default_rig()
    return RigGeometry(r.camera.scaled(0.5), r.projector.scaled(0.5), r.R_proj_from_cam, r.t_proj_from_cam,
                       r.turntable_axis_point_cam, r.turntable_axis_dir_cam)


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    root = tmp_path_factory.mktemp("captures")
    rig = small_rig()
    board = Board("chessboard", (9, 7), 15.0)
    sim = simulate_calibration_captures(rig, board, rng=np.random.default_rng(5), out_dir=root,
                                        turntable_angles_deg=(-30.0, 0.0, 30.0))
    return root, rig


def _copy(root, tmp_path):
    dst = tmp_path / "caps"
    shutil.copytree(root, dst)
    return dst


def _args(root, out, *extra):
    return ["calibrate", "--captures", str(root / "capture_*"), "--sequence", "opencv-graycode",
            "--projector-size", "640x400", "--board", "chessboard", "--board-corners", "9x7", "--square", "15",
            "--out", str(out), *extra]


def test_layout_is_opencv_graycode(captures):
    root, _ = captures
    names = sorted(p.name for p in (root / "capture_00").iterdir())
    assert names[0] == "graycode_00.png" and names[-1] == "graycode_39.png" and len(names) == 40
    pattern = cv2.structured_light.GrayCodePattern.create(640, 400)
    assert pattern.getNumberOfPatternImages() + 2 == 40
    assert json.loads((root / "turntable_01" / "capture.json").read_text()) == {"turntable_angle_deg": 0.0}


def test_cli_calibrates_captures_with_turntable(captures, tmp_path, capsys):
    root, rig = captures
    out = tmp_path / "calibration.json"
    code = main(_args(root, out, "--turntable-captures", str(root / "turntable_*"), "--json",
                      "--export", str(tmp_path / "calibration.yml")))
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads(captured.out)
    for key in ("camera_rms", "projector_rms", "stereo_rms", "poses", "corners"):
        assert key in summary
    assert summary["poses"] == 8 and summary["corners"] == 8 * 63
    assert summary["stereo_rms"] < 0.2
    calibrated = load_calibration(out)
    err = truth_errors(calibrated, rig)
    assert abs(err["camera"]["fx_rel"]) < 2e-3 and abs(err["projector"]["fx_rel"]) < 2e-3, err
    assert abs(err["camera"]["cx_px"]) < 1 and abs(err["camera"]["cy_px"]) < 1, err
    assert err["projector_translation_mm"] < 1.0 and err["projector_rotation_deg"] < 0.1, err
    assert err["turntable_axis_deg"] < 0.2, err
    fs = read_filestorage(tmp_path / "calibration.yml")
    assert np.allclose(fs["camera_matrix"], calibrated.camera.K)


def test_without_turntable_views_warns_and_has_no_axis(captures, tmp_path, capsys):
    root, _ = captures
    out = tmp_path / "calibration.json"
    assert main(_args(root, out)) == 0
    err = capsys.readouterr().err
    assert "no turntable views" in err
    with pytest.raises(InputError, match="no turntable axis"):
        load_calibration(out, require_turntable=True)
    assert not load_calibration(out).has_turntable


def test_pose_without_board_is_named_and_skipped(captures, tmp_path, capsys):
    caps = _copy(captures[0], tmp_path)
    for f in (caps / "capture_03").iterdir():
        cv2.imwrite(str(f), np.full((512, 640), 90, np.uint8))
    code = main(_args(caps, tmp_path / "c.json", "--json"))
    captured = capsys.readouterr()
    assert code == 0
    assert "capture_03" in captured.err and "not found" in captured.err
    assert json.loads(captured.out)["poses"] == 4


def test_wrong_image_count(captures, tmp_path, capsys):
    caps = _copy(captures[0], tmp_path)
    (caps / "capture_02" / "graycode_17.png").unlink()
    assert main(_args(caps, tmp_path / "c.json")) == 3
    err = capsys.readouterr().err
    assert "capture_02" in err and "39 images, but" in err and "40" in err
    assert not (tmp_path / "c.json").exists()


def test_inconsistent_image_sizes(captures, tmp_path, capsys):
    caps = _copy(captures[0], tmp_path)
    img = cv2.imread(str(caps / "capture_01" / "graycode_05.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(caps / "capture_01" / "graycode_05.png"), img[:-8])
    assert main(_args(caps, tmp_path / "c.json")) == 3
    err = capsys.readouterr().err
    assert "graycode_05.png" in err and "same size" in err
    # And between poses.
    caps2 = tmp_path / "caps2"
    shutil.copytree(captures[0], caps2)
    for f in (caps2 / "capture_04").iterdir():
        cv2.imwrite(str(f), cv2.resize(cv2.imread(str(f), cv2.IMREAD_UNCHANGED), (320, 256)))
    assert main(_args(caps2, tmp_path / "c.json")) == 3
    assert "same camera mode" in capsys.readouterr().err


def test_too_few_decoded_pixels(captures, tmp_path, capsys):
    caps = _copy(captures[0], tmp_path)
    # The projector showed white instead of the patterns in three poses: nothing decodes there.
    for name in ("capture_00", "capture_01", "capture_02"):
        files = sorted((caps / name).iterdir())
        white = cv2.imread(str(files[-2]), cv2.IMREAD_UNCHANGED)
        for f in files[:-2]:
            cv2.imwrite(str(f), white)
    assert main(_args(caps, tmp_path / "c.json")) == 3
    err = capsys.readouterr().err
    assert "too few decoded pixels around the corners" in err and "capture_00" in err


def test_bad_arguments(captures, tmp_path, capsys):
    root, _ = captures
    args = _args(root, tmp_path / "c.json")
    args[args.index("640x400")] = "640"
    assert main(args) == 3
    assert "WIDTHxHEIGHT" in capsys.readouterr().err
    assert main(_args(root, tmp_path / "c.yml")) == 3
    assert "--export" in capsys.readouterr().err
    assert main(["calibrate", "--captures", str(tmp_path / "nothing_*"), "--projector-size", "640x400",
                 "--square", "15", "--out", str(tmp_path / "c.json")]) == 3
    assert "no capture folders" in capsys.readouterr().err


def test_phase_sequence_captures(tmp_path):
    rig = small_rig()
    board = Board("chessboard", (9, 7), 15.0)
    sim = simulate_calibration_captures(rig, board, rng=np.random.default_rng(6), sequence="phase",
                                        out_dir=tmp_path, turntable_angles_deg=(-30.0, 0.0, 30.0))
    assert (tmp_path / "capture_00" / "sequence.json").exists()
    summary = calibrate_captures(sim["capture_dirs"], sequence="phase", projector_size=(640, 400), board=board,
                                 turntable_dirs=sim["turntable_dirs"], out_path=tmp_path / "phase.json")
    assert summary["poses"] == 8 and summary["projector_corners"] >= 8 * 60
    err = truth_errors(summary, rig)
    assert json.dumps(summary)  # the summary is JSON-able as it is
    assert abs(err["projector"]["fx_rel"]) < 2e-3 and err["projector_rotation_deg"] < 0.1, err
    assert err["turntable_axis_deg"] < 0.2, err


def test_cli_sim(tmp_path, capsys):
    out = tmp_path / "sim.json"
    assert main(["calibrate", "--sim", "--camera-scale", "0.3", "--seed", "3", "--out", str(out), "--json",
                 "--write-captures", str(tmp_path / "caps")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["poses"] == 10 and summary["truth_errors"]["turntable_axis_deg"] < 0.1
    assert len(list((tmp_path / "caps" / "turntable_04").glob("graycode_*.png"))) == 44
    assert np.allclose(summary["turntable"]["angles_deg"], [-40, -20, 0, 20, 40], atol=0.1)
    assert load_calibration(out).camera.size == (384, 307)


def test_image_names_sort_naturally(tmp_path):
    from rig.calibrating import list_capture_images

    for name in ("img_10.png", "img_2.png", "img_1.png", "notes.txt", ".hidden.png"):
        (tmp_path / name).write_bytes(b"")
    assert [p.name for p in list_capture_images(tmp_path)] == ["img_1.png", "img_2.png", "img_10.png"]


def test_twelve_bit_captures(captures, tmp_path):
    caps = _copy(captures[0], tmp_path)
    for folder in sorted(caps.glob("capture_*"))[3:]:
        shutil.rmtree(folder)  # three poses are enough to check the decoding of 12-bit images
    for folder in sorted(caps.glob("capture_*")):
        for f in folder.iterdir():
            img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
            cv2.imwrite(str(f), img.astype(np.uint16) * 16)  # a 12-bit camera stored in 16-bit PNGs
    summary = calibrate_captures(str(caps / "capture_*"), sequence="opencv-graycode", projector_size=(640, 400),
                                 board="chessboard", board_corners=(9, 7), square=15.0)
    assert summary["poses"] == 3 and summary["projector_corners"] >= 3 * 60
    assert summary["stereo_rms"] < 0.2


def test_single_turntable_view_is_a_free_pose(captures, tmp_path, capsys):
    root, _ = captures
    out = tmp_path / "c.json"
    code = main(_args(root, out, "--turntable-captures", str(root / "turntable_01"), "--json"))
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "only one usable turntable view" in captured.err
    assert json.loads(captured.out)["poses"] == 6


def test_corners_without_support_are_reported(captures, tmp_path, capsys):
    caps = _copy(captures[0], tmp_path)
    # Shadow the left half of one pose's board: its corners there get no decoded pixels.
    for f in sorted((caps / "capture_02").iterdir())[:-2]:
        img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        shadowed = img.copy()
        shadowed[:, :320] = 40
        cv2.imwrite(str(f), shadowed)
    code = main(_args(caps, tmp_path / "c.json", "--json"))
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads(captured.out)
    assert summary["corners_without_projector"] > 0
    assert "capture_02" in captured.err and "could not be carried to the projector" in captured.err
    assert "decoded pixels" in captured.err


def test_the_same_captures_give_the_same_calibration(captures, tmp_path, capsys):
    # OpenCV's solver runs on one thread here: on more, its sums add up in another order on each
    # run, and the same captures gave intrinsics differing in the 7th digit (so did every scan)
    root, _ = captures
    docs = []
    for k in range(2):
        out = tmp_path / f"calibration_{k}.json"
        assert main(_args(root, out, "--turntable-captures", str(root / "turntable_*"))) == 0
        doc = json.loads(out.read_text())
        doc.pop("created")
        docs.append(doc)
    capsys.readouterr()
    assert docs[0] == docs[1]
