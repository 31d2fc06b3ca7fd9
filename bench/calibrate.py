"""Benchmark: the whole calibration, its accuracy against the simulator's truth, and a scan with it.

    .venv/bin/python bench/calibrate.py [--seed 0] [--skip-scan] [--json]

1. The issue's real-capture layout, simulated: camera 1280 x 1024, projector 1024 x 768, a 9 x 7
   corner chessboard of 15 mm squares, five hand-held poses, OpenCV's Gray code (42 images per pose)
   written to disk as ``capture_N/graycode_NN.png``. Timed: ``calibrate_captures`` on those folders
   (reading the PNGs, decoding, corners, local homographies, calibration), target under 15 s; and
   the reference implementation's method (:func:`reference_method`) on the same files.
   (The issue's own real captures are not on this machine; the reference Moreno-Taubin
   implementation reached 0.311 px stereo RMS on them.)
2. The default rig (camera 1280 x 1024, projector 1280 x 800), five free poses and five turntable
   views at -40 ... 40 degrees, against the issue's bounds: focal lengths within 0.1%, principal
   points within 1 px, projector pose within 0.05 mm and 0.01 degree, turntable axis within 0.05
   degree.
3. A simulated scan of a sample object with the recovered calibration and with the true one: the
   RMS distance of the merged clouds (object frame, so the turntable axis counts) to the object's
   surface, and the per-pixel point error of two views triangulated with either rig (the recovered
   points also after one rigid alignment of the camera frame: a calibration fixes the camera frame
   only up to its own tiny rotation, see :func:`per_pixel_errors`). Passes when both are within 10%
   of the truth's. scan.json's camera-frame ``truth_rms_mm`` is printed too; it includes that frame
   offset.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from rig.board import Board
from rig.calibrating import calibrate_captures, truth_errors
from rig.camera_model import PinholeModel, RigGeometry, default_rig
from sim.board_sim import simulate_calibration_captures
from sim.calibration_bench import calibrate_sim


def issue_rig() -> RigGeometry:
    """The default rig with the issue's 1024 x 768 projector (the same field of view)."""
    r = default_rig()
    s = 1024 / 1280
    K = r.projector.K.copy()
    K[0, 0] *= s
    K[1, 1] *= s
    K[0, 2], K[1, 2] = 511.5, 383.5 + 20.0
    projector = PinholeModel(K, r.projector.dist, (1024, 768))
    return RigGeometry(r.camera, projector, r.R_proj_from_cam, r.t_proj_from_cam,
                       r.turntable_axis_point_cam, r.turntable_axis_dir_cam)


def reference_method(capture_dirs, projector_size, board: Board, camera_rig: RigGeometry) -> dict:
    """The reference Python implementation's method, re-implemented for comparison on the same files.

    As that implementation does it: plain ``findChessboardCorners`` on the white frame (no sub-pixel
    refinement), a ``2 ceil(w / 180) + 1`` pixel window, OpenCV's thresholds (black 40, white 5),
    corners with fewer than ``ceil(w / 180)^2`` decoded pixels silently skipped, one least-squares
    homography per corner (no outlier rejection), ``calibrateCamera`` for each device, then
    ``stereoCalibrate`` with its default flags (intrinsics fixed). Decoding uses our vectorised
    decoder, which gives exactly what its per-pixel ``getProjPixel`` loop gives.
    """
    import math

    import cv2

    from rig.calibrating import list_capture_images
    from rig.graycode import GrayCodeLayout, decode_graycode

    lay = GrayCodeLayout(*projector_size)
    objp = board.object_points().astype(np.float32)
    cam_obj, cam_pts, pro_obj, pro_pts, cam_pts2 = [], [], [], [], []
    skipped = 0
    t0 = time.perf_counter()
    for d in capture_dirs:
        imgs = np.stack([cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in list_capture_images(d)])
        white, black = imgs[lay.white_index], imgs[lay.black_index]
        h, w = white.shape
        half = int(math.ceil(w / 180))
        ok, corners = cv2.findChessboardCorners(white, board.corners)
        if not ok:
            continue
        corners = corners.reshape(-1, 2)
        maps = decode_graycode(imgs, projector_size, white_threshold=5, black_threshold=40)
        po, pp, cc = [], [], []
        for c, o in zip(corners, objp):
            x0, y0 = int(round(c[0])) - half, int(round(c[1])) - half
            win = maps.valid[y0:y0 + 2 * half + 1, x0:x0 + 2 * half + 1]
            yy, xx = np.nonzero(win)
            if len(xx) < half ** 2:
                skipped += 1
                continue
            src = np.stack([xx + x0, yy + y0], 1).astype(np.float64)
            dst = np.stack([maps.column[yy + y0, xx + x0], maps.row[yy + y0, xx + x0]], 1).astype(np.float64)
            H, _ = cv2.findHomography(src, dst)
            q = H @ np.array([c[0], c[1], 1.0])
            po.append(o); pp.append(q[:2] / q[2]); cc.append(c)
        cam_obj.append(objp); cam_pts.append(corners.astype(np.float32))
        pro_obj.append(np.float32(po)); pro_pts.append(np.float32(pp)); cam_pts2.append(np.float32(cc))
    cam_size = camera_rig.camera.size
    rms_c, Kc, dc, _, _ = cv2.calibrateCamera(cam_obj, cam_pts, cam_size, None, None)
    rms_p, Kp, dp, _, _ = cv2.calibrateCamera(pro_obj, pro_pts, tuple(projector_size), None, None)
    rms_s, Kc, dc, Kp, dp, R, T, _, _ = cv2.stereoCalibrate(pro_obj, cam_pts2, pro_pts, Kc, dc, Kp, dp, cam_size)
    seconds = time.perf_counter() - t0
    summary = {"camera": PinholeModel(Kc, dc.ravel(), cam_size).to_json(),
               "projector": PinholeModel(Kp, dp.ravel(), tuple(projector_size)).to_json(),
               "R_proj_from_cam": R, "t_proj_from_cam": T.ravel()}
    return {"seconds": round(seconds, 2), "camera_rms": rms_c, "projector_rms": rms_p, "stereo_rms": rms_s,
            "corners_skipped": skipped, "truth_errors": truth_errors(summary, camera_rig)}


def bench_layout(seed: int) -> dict:
    rig = issue_rig()
    board = Board("chessboard", (9, 7), 15.0)
    with tempfile.TemporaryDirectory(prefix="calib-bench-") as tmp:
        t0 = time.perf_counter()
        sim = simulate_calibration_captures(rig, board, rng=np.random.default_rng(seed), out_dir=tmp,
                                            turntable_angles_deg=())
        t_render = time.perf_counter() - t0
        t0, c0 = time.perf_counter(), time.process_time()
        out = calibrate_captures(str(Path(tmp) / "capture_*"), sequence="opencv-graycode",
                                 projector_size=(1024, 768), board="chessboard", board_corners=(9, 7),
                                 square=15.0, out_path=Path(tmp) / "calibration.json")
        t_cal, c_cal = time.perf_counter() - t0, time.process_time() - c0
        reference = reference_method(sim["capture_dirs"], (1024, 768), board, rig)
    return {"poses": out["poses"], "images_per_pose": len(sim["views"][0]["images"]),
            "render_s": round(t_render, 2), "calibrate_s": round(t_cal, 2), "calibrate_cpu_s": round(c_cal, 2),
            "target_s": 15.0, "reference_method": reference,
            "timings_s": out["timings_s"], "camera_rms": out["camera_rms"], "projector_rms": out["projector_rms"],
            "stereo_rms": out["stereo_rms"], "truth_errors": truth_errors(out, rig)}


def check_accuracy(err: dict) -> dict:
    checks = {}
    for dev in ("camera", "projector"):
        checks[f"{dev} focal within 0.1%"] = max(abs(err[dev]["fx_rel"]), abs(err[dev]["fy_rel"])) < 1e-3
        checks[f"{dev} principal point within 1 px"] = max(abs(err[dev]["cx_px"]), abs(err[dev]["cy_px"])) < 1.0
    checks["projector translation within 0.05 mm"] = err["projector_translation_mm"] < 0.05
    checks["projector rotation within 0.01 deg"] = err["projector_rotation_deg"] < 0.01
    if "turntable_axis_deg" in err:
        checks["turntable axis within 0.05 deg"] = err["turntable_axis_deg"] < 0.05
    return checks


def merged_surface_rms(job: Path, mesh_path: str, scale: float) -> float:
    """RMS distance of every view's cloud (object frame) to the object's surface."""
    from geometry.mesh_distance import MeshDistance
    from sim.scan_rig import load_object

    V, F = load_object(mesh_path)
    distance = MeshDistance(V * scale, F)
    d2 = [distance(_read_points(ply)) ** 2 for ply in sorted((job / "views").glob("*/cloud.ply"))]
    return float(np.sqrt(np.mean(np.concatenate(d2))))


def _read_points(ply: Path) -> np.ndarray:
    import open3d as o3d

    return np.asarray(o3d.io.read_point_cloud(str(ply)).points)


def _kabsch(A: np.ndarray, B: np.ndarray):
    """Rigid ``(R, t)`` minimising ``|R A + t - B|`` over corresponding rows."""
    ca, cb = A.mean(axis=0), B.mean(axis=0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cb - R @ ca


def per_pixel_errors(calibration: Path, seed: int, obj: str = "sample:vase", angles=(0.0, 2.0)) -> dict:
    """Triangulate the same decoded views with the true and the recovered rig, pixel by pixel.

    A calibration is only defined up to the choice of the camera frame: a principal point 0.2 px off
    turns the recovered camera frame by 1e-4 rad against the true one, which moves every point at
    400 mm by 0.04 mm without changing the shape. So the recovered points are also compared after
    the best rigid alignment to the truth (one transform for all views: the frame, not per view).
    """
    from rig.calibration import load_calibration
    from rig.patterns import PhaseShiftSequence, default_periods, phase_patterns
    from rig.phase_decode import decode_phase
    from rig.scanning import placement
    from sim.scan_rig import load_object
    from rig.triangulate import triangulate
    from sim.structured_light_sim import StructuredLightSim

    truth_rig, recovered = default_rig(), load_calibration(calibration)
    V, F = load_object(obj)
    T, scale = placement(V, mesh_path=obj)
    T_place = np.eye(4)
    T_place[:3, 3] = T[:3, 3]
    sim = StructuredLightSim(V * scale, F, truth_rig, turntable_from_object=T_place)
    pw, ph = truth_rig.projector.size
    seq = PhaseShiftSequence((pw, ph), 4, default_periods(pw), (), 2.2)
    patterns = phase_patterns(seq)
    rng = np.random.default_rng(seed)
    P_t, P_r, P_true = [], [], []
    for angle in angles:
        maps = decode_phase(sim.render_sequence(patterns, angle, rng=rng), seq)
        _, map_t = triangulate(maps, truth_rig, return_map=True)
        _, map_r = triangulate(maps, recovered, return_map=True)
        good = np.isfinite(map_t[..., 2]) & np.isfinite(map_r[..., 2])
        truth = sim.truth(angle).points_cam
        P_t.append(map_t[good]); P_r.append(map_r[good]); P_true.append(truth[good])
    P_t, P_r, P_true = (np.concatenate(a) for a in (P_t, P_r, P_true))
    R, t = _kabsch(P_r, P_true)
    rms = lambda d: float(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))  # noqa: E731
    return {"points": int(len(P_true)), "truth_rms_mm": rms(P_t - P_true), "recovered_rms_mm": rms(P_r - P_true),
            "recovered_aligned_rms_mm": rms(P_r @ R.T + t - P_true),
            "frame_rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))),
            "frame_translation_mm": float(np.linalg.norm(t))}


def bench_scan(calibration: Path, seed: int, views: int = 4, obj: str = "sample:vase") -> dict:
    from rig.scanning import scan_job

    out = {}
    with tempfile.TemporaryDirectory(prefix="calib-scan-") as tmp:
        for name, cal in (("truth", None), ("recovered", str(calibration))):
            job = Path(tmp) / name
            s = scan_job(job, obj, views=views, calibration=cal, sim=True, rng=np.random.default_rng(seed),
                         save_maps=False)
            out[name] = {"camera_frame_rms_mm": s["truth_rms_mm"],
                         "object_frame_rms_mm": merged_surface_rms(job, obj, s["object_scale"]),
                         "points": s["points_total"]}
    for key in ("camera_frame_rms_mm", "object_frame_rms_mm"):
        out[f"{key}_ratio"] = out["recovered"][key] / out["truth"][key]
    out["per_pixel"] = pp = per_pixel_errors(calibration, seed, obj)
    out["per_pixel_aligned_ratio"] = pp["recovered_aligned_rms_mm"] / pp["truth_rms_mm"]
    # What a user gets (the merged clouds in the object frame) and the shape pixel by pixel.
    out["within_10_percent"] = out["object_frame_rms_mm_ratio"] <= 1.10 and out["per_pixel_aligned_ratio"] <= 1.10
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-scan", action="store_true", help="leave out the scan comparison")
    ap.add_argument("--skip-layout", action="store_true", help="leave out the five-pose layout benchmark")
    ap.add_argument("--board", choices=("chessboard", "charuco"), default="chessboard",
                    help="board of the default-rig calibration (default chessboard)")
    ap.add_argument("--sequence", choices=("opencv-graycode", "phase"), default="opencv-graycode",
                    help="sequence of the default-rig calibration (default opencv-graycode)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    report = {}
    if not args.skip_layout:
        report["layout_five_poses"] = bench_layout(args.seed)
    with tempfile.TemporaryDirectory(prefix="calib-full-") as tmp:
        path = Path(tmp) / "calibration.json"
        t0 = time.perf_counter()
        full = calibrate_sim(path, rng=np.random.default_rng(args.seed + 1), sequence=args.sequence,
                             board=Board(args.board, (9, 7), 15.0))
        report["default_rig_with_turntable"] = {
            "board": args.board, "sequence": args.sequence, "seconds": round(time.perf_counter() - t0, 2),
            "timings_s": full["timings_s"], "poses": full["poses"], "camera_rms": full["camera_rms"],
            "projector_rms": full["projector_rms"], "stereo_rms": full["stereo_rms"],
            "truth_errors": full["truth_errors"], "checks": check_accuracy(full["truth_errors"])}
        if not args.skip_scan:
            report["scan_with_recovered_calibration"] = bench_scan(path, args.seed)
    if args.json:
        print(json.dumps(report, indent=2))
        return
    lay = report.get("layout_five_poses")
    if lay:
        _print_layout(lay)
    full = report["default_rig_with_turntable"]
    print(f"default rig ({full['board']}, {full['sequence']}), {full['poses']} poses with turntable: RMS camera "
          f"{full['camera_rms']:.3f}, projector {full['projector_rms']:.3f}, stereo {full['stereo_rms']:.3f} px")
    for k, v in full["truth_errors"].items():
        print(f"  {k}: {v}")
    for k, ok in full["checks"].items():
        print(f"  [{'ok' if ok else 'FAIL'}] {k}")
    if "scan_with_recovered_calibration" in report:
        _print_scan(report["scan_with_recovered_calibration"])


def _print_layout(lay: dict) -> None:
    print(f"five poses, {lay['images_per_pose']} images each (1280x1024 camera, 1024x768 projector): "
          f"calibrate_captures {lay['calibrate_s']:.2f} s wall, {lay['calibrate_cpu_s']:.2f} s CPU (target < 15 s); "
          f"render {lay['render_s']:.1f} s")
    print(f"  RMS camera {lay['camera_rms']:.3f} px, projector {lay['projector_rms']:.3f} px, "
          f"stereo {lay['stereo_rms']:.3f} px (reference on the real captures: 0.316 / 0.203 / 0.311)")
    ref = lay["reference_method"]
    print(f"  the reference's method on the same files: RMS camera {ref['camera_rms']:.3f}, projector "
          f"{ref['projector_rms']:.3f}, stereo {ref['stereo_rms']:.3f} px, {ref['corners_skipped']} corners skipped")
    for name, e in (("ours", lay["truth_errors"]), ("reference", ref["truth_errors"])):
        print(f"  {name:9s} vs truth: focal cam {100 * e['camera']['fx_rel']:+.3f}%, proj "
              f"{100 * e['projector']['fx_rel']:+.3f}%; principal point cam ({e['camera']['cx_px']:+.2f}, "
              f"{e['camera']['cy_px']:+.2f}) px, proj ({e['projector']['cx_px']:+.2f}, {e['projector']['cy_px']:+.2f}) px; "
              f"projector pose {e['projector_translation_mm']:.3f} mm, {e['projector_rotation_deg']:.4f} deg")


def _print_scan(s: dict) -> None:
    for name in ("truth", "recovered"):
        print(f"  scan with {name} calibration: camera-frame RMS {s[name]['camera_frame_rms_mm']:.4f} mm, "
              f"object-frame RMS to the surface {s[name]['object_frame_rms_mm']:.4f} mm")
    pp = s["per_pixel"]
    print(f"  per pixel ({pp['points']} points): truth {pp['truth_rms_mm']:.4f} mm, recovered "
          f"{pp['recovered_rms_mm']:.4f} mm, recovered after the best rigid frame alignment "
          f"{pp['recovered_aligned_rms_mm']:.4f} mm (frame {pp['frame_rotation_deg']:.4f} deg, "
          f"{pp['frame_translation_mm']:.3f} mm)")
    print(f"  [{'ok' if s['within_10_percent'] else 'FAIL'}] scan with the recovered calibration within 10% "
          f"of the truth's (object frame ratio {s['object_frame_rms_mm_ratio']:.3f}, per-pixel aligned ratio "
          f"{s['per_pixel_aligned_ratio']:.3f}; camera frame unaligned {s['camera_frame_rms_mm_ratio']:.3f})")


if __name__ == "__main__":
    main()
