"""SLMaster's SinusCompleGrayCode: its code against ours, and the real plaque recording in ../shared.

The plaque is a real recording (a camera and a DLP projector, not our simulator) of a plaster cast of
an eye with its brow, lids and cheek. Nobody knows its true shape, so the checks are what any real
scan of it must show: the lit cast triangulates almost whole, the surface is smooth at the noise
level the capture itself predicts, the relief is there, and every point lies inside the rig's
working range (SLMaster's monocular configuration: 0 to 1500 mm). The cast's border is the face's
own surface, not a flat plate: a plane through a 20-pixel band along it leaves 8.4 mm RMS, so
flatness is checked where it holds, in small patches (7 x 7 pixels, about 3 mm).
"""
from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from geometry.errors import InputError
from rig.cli import main
from rig.slmaster import SinusCompleGrayCode, decode_slmaster, read_slmaster_calibration, slmaster_patterns
from tests.shared_data import PLAQUE, needs_plaque



def test_patterns_decode_to_their_own_columns():
    """SLMaster's generator, decoded by the decoder: each projector column comes back."""
    layout = SinusCompleGrayCode(480, 8, shifts=8, cycles=16)
    pats = slmaster_patterns(layout)
    assert pats.shape == (8 + 5, 8, 480) and layout.period == 30
    # as a camera would see it: dimmer than the projector, so that nothing saturates
    seen = (pats.astype(np.float32) * 0.8 + 10).astype(np.uint8)
    maps = decode_slmaster(seen, layout)
    truth = np.broadcast_to(np.arange(480.0), (8, 480))
    assert maps.valid.mean() > 0.99
    # 8-bit rounding of the fringes leaves a few hundredths of a pixel
    assert np.nanmax(np.abs(maps.column - truth)) < 0.05
    # the half-period code is the third check: a flipped last Gray-code bit is caught
    bad = seen.copy()
    bad[-1, :, 100:110] = 255 - bad[-1, :, 100:110]
    hurt = decode_slmaster(bad, layout)
    assert hurt.masks["unwrap_failure"][:, 100:110].any()


def test_bad_sequences_are_refused():
    layout = SinusCompleGrayCode(480, 8, shifts=8, cycles=16)
    with pytest.raises(InputError, match="needs 13 images, got 12"):
        decode_slmaster(np.zeros((12, 8, 480), np.uint8), layout)
    with pytest.raises(InputError, match="power of two"):
        SinusCompleGrayCode(480, 8, cycles=12)


@needs_plaque
def test_calibration_import_reads_the_pose_camera_to_projector(tmp_path):
    doc = read_slmaster_calibration(PLAQUE / "caliInfo.yml", (1920, 1024))
    assert doc["camera_size"] == [1280, 1024] and doc["projector_size"] == [1920, 1024]
    fs = cv2.FileStorage(str(PLAQUE / "caliInfo.yml"), cv2.FILE_STORAGE_READ)
    assert np.allclose(doc["R_proj_from_cam"], fs.getNode("Rlp").mat())
    assert doc["turntable_axis_point_cam"] is None
    fs.release()
    with pytest.raises(InputError, match="lacks"):
        bad = tmp_path / "bad.yml"
        fs = cv2.FileStorage(str(bad), cv2.FILE_STORAGE_WRITE)
        fs.write("M1", np.eye(3))
        fs.release()
        read_slmaster_calibration(bad, (1920, 1024))


@pytest.fixture(scope="module")
def plaque_scan(tmp_path_factory):
    root = tmp_path_factory.mktemp("plaque")
    cal = root / "calibration.json"
    assert main(["calibrate", "--import", str(PLAQUE / "caliInfo.yml"), "--projector-size", "1920x1024",
                 "--out", str(cal)]) == 0
    job = root / "job"
    assert main(["scan", "--captures", str(PLAQUE / "images"), "--sequence", "slmaster", "--calibration", str(cal),
                 "--views", "1", "--out", str(job), "--json"]) == 0
    return root, cal, job


def _read_cloud(path):
    import open3d as o3d

    return np.asarray(o3d.io.read_point_cloud(str(path)).points)


def _patch_rms(P, t=7):
    """Plane-fit RMS of every whole t x t patch of an organised point map (h, w, 3)."""
    h, w, _ = P.shape
    H, W = h // t * t, w // t * t
    Q = P[:H, :W].reshape(H // t, t, W // t, t, 3).transpose(0, 2, 1, 3, 4).reshape(-1, t * t, 3)
    Q = Q[np.isfinite(Q[..., 2]).all(axis=1)]
    X = Q - Q.mean(axis=1, keepdims=True)
    smallest = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", X, X))[:, 0]
    return np.sqrt(np.maximum(smallest, 0) / (t * t))


@needs_plaque
def test_plaque_scan_makes_the_cast(plaque_scan, capsys):
    root, cal, job = plaque_scan
    summary = json.loads((job / "scan.json").read_text())
    view = summary["views"][0]
    assert summary["frame"] == "camera" and summary["gamma_note"].startswith("not recorded")
    pose = json.loads((job / "views" / "00" / "pose.json").read_text())
    assert pose["frame"] == "camera" and pose["turntable"] is False
    assert (job / "views" / "00" / "quality.png").is_file()
    # most of the lit cast triangulates: 216,000 pixels decode, about 210,000 make points
    decoded = view["pixels"]["point"] + sum(v for k, v in view["pixels"].items()
                                            if k not in ("unlit", "point", "low_modulation", "saturated"))
    assert view["points"] > 200_000 and view["points"] > 0.95 * decoded
    P = _read_cloud(job / "views" / "00" / "cloud.ply")
    assert len(P) == view["points"]
    # every point inside the rig's working range, the cast itself at 0.69 to 0.79 m
    assert np.all((P[:, 2] > 0) & (P[:, 2] < 1500))
    assert 650 < np.percentile(P[:, 2], 1) and np.percentile(P[:, 2], 99) < 850


@needs_plaque
def test_plaque_is_smooth_at_the_noise_the_capture_predicts(plaque_scan):
    from rig.calibration import load_calibration
    from rig.recording import read_recording, recording_files
    from rig.triangulate import triangulate

    _, cal, _ = plaque_scan
    rig = load_calibration(cal)
    maps = decode_slmaster(read_recording(recording_files(PLAQUE / "images")), SinusCompleGrayCode())
    _, P = triangulate(maps, rig, return_map=True)
    # The depth that one pixel's phase noise stands for: the column's predicted spread (from the
    # fit residual of the 12 fringes) times the depth a column is worth there (about 1.9 mm).
    _, ahead = triangulate(dataclasses.replace(maps, column=maps.column + 0.5), rig, return_map=True, min_neighbours=0)
    _, behind = triangulate(dataclasses.replace(maps, column=maps.column - 0.5), rig, return_map=True, min_neighbours=0)
    good = np.isfinite(P[..., 2])
    per_column = np.abs(ahead[..., 2] - behind[..., 2])[good]
    predicted = float(np.median(maps.coord_std[good] * per_column))
    assert 1.5 < np.median(per_column) < 2.5 and 0.3 < predicted < 0.9
    patch = np.median(_patch_rms(P))
    # smooth: patches of about 3 mm are flat to within the predicted noise (measured 0.28 mm
    # against 0.55 mm predicted: the residual of dithered fringes overstates the random part)
    assert 0.1 < patch < predicted
    # the relief stands out: the cast spans tens of millimetres off its best plane
    X = P[good]
    centre = X.mean(axis=0)
    normal = np.linalg.svd(X - centre, full_matrices=False)[2][2]
    off = (X - centre) @ normal
    assert np.percentile(off, 95) - np.percentile(off, 5) > 30


@needs_plaque
def test_plaque_pose_read_the_other_way_is_not_the_cast(plaque_scan):
    """The check of a foreign pose's direction: read as projector-to-camera, the same captures put
    the cast beyond the rig's working range and far from smooth."""
    from rig.calibration import load_calibration
    from rig.camera_model import RigGeometry
    from rig.recording import read_recording, recording_files
    from rig.triangulate import triangulate

    _, cal, _ = plaque_scan
    rig = load_calibration(cal)
    R, t = rig.R_proj_from_cam, rig.t_proj_from_cam
    other = RigGeometry(rig.camera, rig.projector, R.T, -R.T @ t, None, None)
    maps = decode_slmaster(read_recording(recording_files(PLAQUE / "images")), SinusCompleGrayCode())
    _, P = triangulate(maps, other, return_map=True)
    assert np.nanmedian(P[..., 2]) > 1500
    assert np.median(_patch_rms(P)) > 1.0


@needs_plaque
def test_recording_errors_name_the_file(plaque_scan, tmp_path, capsys):
    root, cal, _ = plaque_scan
    # the wrong sequence for this recording: the count is named, with SLMaster's order
    assert main(["scan", "--captures", str(PLAQUE / "images"), "--sequence", "graycode", "--calibration", str(cal),
                 "--views", "1", "--out", str(tmp_path / "a")]) == 3
    err = capsys.readouterr().err
    assert "18 images" in err and "hold" in err
    # images of another size than the calibration's camera
    small = tmp_path / "small"
    small.mkdir()
    for i in range(18):
        cv2.imwrite(str(small / f"{i:02d}.png"), np.zeros((512, 640), np.uint8))
    assert main(["scan", "--captures", str(small), "--sequence", "slmaster", "--calibration", str(cal),
                 "--views", "1", "--out", str(tmp_path / "b")]) == 3
    err = capsys.readouterr().err
    assert "640x512" in err and "1280x1024" in err and "00.png" in err
    # a foreign calibration handed to the scanner directly: told to import it
    assert main(["scan", "--captures", str(PLAQUE / "images"), "--sequence", "slmaster", "--calibration",
                 str(PLAQUE / "caliInfo.yml"), "--views", "1", "--out", str(tmp_path / "c")]) == 3
    assert "rig calibrate --import" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() or not (tmp_path / "a" / "scan.json").exists()


@needs_plaque
@pytest.mark.slow
def test_plaque_meshes_to_an_open_surface_in_the_camera_frame(plaque_scan, capsys):
    """The real recording all the way to a mesh: one view, no turntable, so no registration."""
    _, _, job = plaque_scan
    capsys.readouterr()
    assert main(["mesh", str(job), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["registration"]["method"] == "none" and "camera frame" in report["frame"]
    topo = report["topology"]
    assert topo["genus"] == 0 and topo["boundaries"] == 1 and topo["components"] == 1
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(job / "mesh.ply"))
    V = np.asarray(mesh.vertices)
    # the cast, about 220 mm across at 0.7 m (530 pixels of a 1754-pixel focal length), as the scan saw it
    assert np.all((V[:, 2] > 650) & (V[:, 2] < 850))
    assert 180 < np.ptp(V[:, 0]) < 280 and 180 < np.ptp(V[:, 1]) < 280


@needs_plaque
def test_plaque_weaves_at_the_station_defaults(plaque_scan, tmp_path, capsys):
    """The real scan's mesh cut into strips as an operator would (24 + 24, 200 mm, the defaults):
    the figures issue 15 asks of every shape, on a surface our simulator did not make. Its fine
    relief is what the paper's strips must bridge: at 24 + 24 they cover 0.973 / 0.978 of it."""
    _, _, job = plaque_scan
    if not (job / "mesh.ply").is_file():
        assert main(["mesh", str(job), "--json"]) == 0
    out = tmp_path / "fol"
    capsys.readouterr()
    assert main(["foliate", str(job / "mesh.ply"), "--strips", "24", "--strips-v", "24", "--size", "200",
                 "--out", str(out), "--json"]) == 0
    report = json.loads((out / "report.json").read_text())["strips"]
    for f in "hv":
        widths = report["rung_widths_mm"][f]
        assert widths["spread"] <= 3.0, (f, widths)  # 2.03 / 2.20 measured
        assert widths["p5"] >= 3.0, (f, widths)  # 3.95 / 3.39
        assert 0.97 <= report["coverage"][f] <= 1.03, (f, report["coverage"])
    assert report["distance_to_mesh_mm"]["max_rel_diagonal"] <= 0.015  # 0.87%
    assert report["marks_apart_mm"]["max"] <= 1.0  # 0.25 mm (1.00 before the marks' last try)
    assert report["flattening"]["sides"]["within"]
    assert report["weave"]["conflicts"] == 0  # a disc: no seams, so over and under alternate everywhere
