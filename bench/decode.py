"""Benchmark: decode and triangulate one view (12 images at 1280 x 1024), and OpenCV's decoder.

    .venv/bin/python bench/decode.py [--object ring] [--repeat 5] [--json]

The two figures issue 24 tracks come first: the real plaque view (below) and a whole-frame Gray
code with rows (a chessboard filling a 1280 x 1024 camera, OpenCV's 42-image layout for a
1024 x 768 projector 620 mm above the camera at 3.6 m, the real rig's noise and defocus), each
decoded and triangulated. Before issue 24: 0.18 s and 0.77 s; the targets 0.2 s and 0.5 s.

First the real view: SLMaster's plaque recording in ``../shared/data/captures`` (1280 x 1024, 12
phase shifts and 6 complementary Gray-code images), decoded and triangulated by us, timed over
``--repeat`` runs (the target: under 0.5 s), beside OpenCV's own phase decoder
(``SinusoidalPattern``, 3-step PSP with spatial unwrapping) on the same view's shifts 0, 4 and 8,
which are exactly a 3-step sequence; its wrapped phase is compared with ours (best constant offset).
Then the simulated view:

One view of a sample object is rendered by the simulator at the default rig's full resolution:

* ours: 3 frequencies x 4 steps (12 images), temporal unwrapping, triangulation with distortion;
  timed over ``--repeat`` runs (the camera's pixel rays are computed once per rig and excluded;
  their one-off cost is printed separately);
* OpenCV: ``cv2.structured_light.SinusoidalPattern`` (3-step PSP, the same 20-pixel period,
  spatial unwrapping) on its own 3 patterns rendered on the same view, once as OpenCV generates
  them and once gamma pre-corrected like ours. Its phase is relative (no projector
  correspondence), so each connected region is given its best offset from the truth before errors
  are measured (the most favourable reading), then triangulated with our triangulator. Its
  wrapped phase is also compared with the truth directly (best sign and offset), which does not
  depend on unwrapping.

Errors are against the simulator's ground truth: projector column (pixels) and 3D points (mm).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import cv2
import numpy as np

from rig.camera_model import default_rig
from rig.patterns import PhaseShiftSequence, phase_patterns
from rig.phase_decode import PhaseMaps, decode_phase
from rig.triangulate import triangulate
from sim.samples import sample_object
from sim.structured_light_sim import SimOptics, StructuredLightSim


def _point_errors(cloud_map, truth):
    good = np.isfinite(cloud_map[..., 2])
    d = np.linalg.norm(cloud_map[good] - truth.points_cam[good], axis=1)
    return good, d


def _as_maps(column, valid, mean):
    h, w = valid.shape
    zeros = np.zeros((h, w), np.float32)
    return PhaseMaps(column=np.where(valid, column, np.nan), row=None, valid=valid, mean=mean.astype(np.float32),
                     modulation=zeros, quality=zeros, coord_std=zeros, masks={}, wrapped={}, level_modulation={},
                     noise_sigma=float("nan"), phase_noise=float("nan"), noise_model=(0.0, 0.0))


def run_ours(images, seq, rig, truth, repeat):
    times, t_dec, t_tri, cpu = [], [], [], []
    for _ in range(repeat):
        c0 = time.process_time()
        t0 = time.perf_counter()
        maps = decode_phase(images, seq)
        t1 = time.perf_counter()
        cloud = triangulate(maps, rig)
        t2 = time.perf_counter()
        cpu.append(time.process_time() - c0)
        times.append(t2 - t0)
        t_dec.append(t1 - t0)
        t_tri.append(t2 - t1)
    _, P = triangulate(maps, rig, return_map=True)
    v = maps.valid
    col_err = maps.column[v] - truth.proj_uv[..., 0][v]
    wrapped_rms = float(np.sqrt(np.mean((col_err * 2 * np.pi / seq.column_periods[-1]) ** 2)))
    good, d = _point_errors(P, truth)
    return {
        "images": int(len(images)),
        "time_s_min": min(times), "time_s_median": statistics.median(times), "cpu_s_min": min(cpu),
        "decode_s_min": min(t_dec), "triangulate_s_min": min(t_tri),
        "valid_pixels": int(v.sum()), "points": int(good.sum()),
        "column_rms_px": float(np.sqrt(np.mean(col_err ** 2))),
        "wrapped_phase_rms_rad": wrapped_rms,
        "unwrap_errors": int(np.sum(np.abs(col_err) > seq.column_periods[-1] / 2)),
        "point_rms_mm": float(np.sqrt(np.mean(d ** 2))),
        "point_p99_mm": float(np.percentile(d, 99)),
        "phase_noise_estimate_rad": maps.phase_noise,
    }


def run_opencv(sim, rig, angle, truth, repeat, rng, gamma_precorrect):
    pw, ph = rig.projector.size
    params = cv2.structured_light.SinusoidalPattern.Params()
    params.width, params.height = pw, ph
    period = 20.0
    params.nbrOfPeriods = int(round(pw / period))
    params.methodId = cv2.structured_light.PSP
    params.setMarkers = False
    sp = cv2.structured_light.SinusoidalPattern_create(params)
    _, patterns = sp.generate()
    patterns = [np.asarray(p) for p in patterns]
    if gamma_precorrect:
        lut = np.round(255 * (np.arange(256) / 255.0) ** (1 / sim.optics.projector_gamma)).astype(np.uint8)
        patterns = [lut[p] for p in patterns]
    images = [sim.render(p, angle, rng=rng) for p in patterns]
    w, h = rig.camera.size
    times, cpu = [], []
    for _ in range(repeat):
        c0 = time.process_time()
        t0 = time.perf_counter()
        wrapped, shadow = sp.computePhaseMap(images)
        unwrapped = sp.unwrapPhaseMap(wrapped, (w, h), shadowMask=shadow)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    phase = np.asarray(unwrapped, np.float64)
    wrapped = np.asarray(wrapped, np.float64)
    valid = (np.asarray(shadow) > 0) & truth.lit & np.isfinite(phase)
    u_true = truth.proj_uv[..., 0]
    true_phase = 2 * np.pi * u_true / period
    # wrapped phase against the truth, independent of unwrapping: best sign and constant offset
    wrapped_rms = None
    for sign in (1.0, -1.0):
        d = np.exp(1j * (wrapped[valid] - sign * true_phase[valid]))
        r = np.angle(d * np.conj(np.mean(d) / abs(np.mean(d))))
        rms = float(np.sqrt(np.mean(r ** 2)))
        if wrapped_rms is None or rms < wrapped_rms:
            wrapped_rms, best_sign = rms, sign
    # relative phase: give each connected region its best offset from the truth (the most
    # favourable reading of a spatially unwrapped phase)
    n_comp, labels = cv2.connectedComponents(valid.astype(np.uint8), connectivity=4)
    u = best_sign * phase * period / (2 * np.pi)
    u_est = np.full(u.shape, np.nan)
    lab = labels[valid]
    diff = (u_true - u)[valid]
    offsets = np.zeros(n_comp)
    order = np.argsort(lab, kind="stable")
    bounds = np.searchsorted(lab[order], np.arange(n_comp + 1))
    for c in range(1, n_comp):
        part = diff[order[bounds[c]:bounds[c + 1]]]
        if part.size:
            offsets[c] = np.median(part)
    u_est[valid] = u[valid] + offsets[lab]
    err = (u_est - u_true)[valid]
    wrong = np.abs(err) > period / 2
    valid_ok = valid.copy()
    valid_ok[valid] = ~wrong
    mean = np.mean(np.stack(images).astype(np.float32), axis=0)
    cloud, P = triangulate(_as_maps(u_est, valid_ok, mean), rig, return_map=True)
    good, d = _point_errors(P, truth)
    return {
        "images": 3, "gamma_precorrected": gamma_precorrect,
        "time_s_min": min(times), "time_s_median": statistics.median(times), "cpu_s_min": min(cpu),
        "valid_pixels": int(valid.sum()),
        "wrapped_phase_rms_rad": wrapped_rms,
        "regions": int(n_comp - 1),
        "unwrap_errors": int(wrong.sum()),
        "column_rms_px": float(np.sqrt(np.mean(err[~wrong] ** 2))) if (~wrong).any() else None,
        "points": int(good.sum()),
        "point_rms_mm": float(np.sqrt(np.mean(d ** 2))) if d.size else None,
        "point_p99_mm": float(np.percentile(d, 99)) if d.size else None,
    }


PLAQUE = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "captures", "slmaster_plaque")


def run_real(repeat):
    """The plaque: ours (decode + triangulate) and OpenCV's 3-step decoder on the same view."""
    from rig.camera_model import RigGeometry
    from rig.recording import read_recording, recording_files
    from rig.slmaster import SinusCompleGrayCode, decode_slmaster, read_slmaster_calibration
    from rig.triangulate import _cached_rays

    doc = read_slmaster_calibration(os.path.join(PLAQUE, "caliInfo.yml"), (1920, 1024))
    rig = RigGeometry.from_json(doc)
    images = read_recording(recording_files(os.path.join(PLAQUE, "images")))
    layout = SinusCompleGrayCode(1920, 1024, shifts=12, cycles=32)
    t0 = time.perf_counter()
    _cached_rays(rig)
    t_rays = time.perf_counter() - t0
    t_dec, t_tri, t_all, cpu = [], [], [], []
    for _ in range(repeat):
        c0 = time.process_time()
        t0 = time.perf_counter()
        maps = decode_slmaster(images, layout)
        t1 = time.perf_counter()
        cloud = triangulate(maps, rig)
        t2 = time.perf_counter()
        cpu.append(time.process_time() - c0)
        t_dec.append(t1 - t0)
        t_tri.append(t2 - t1)
        t_all.append(t2 - t0)
    h, w = images.shape[1:]
    params = cv2.structured_light.SinusoidalPattern.Params()
    params.width, params.height = 1920, 1024
    params.nbrOfPeriods = 32
    params.methodId = cv2.structured_light.PSP
    params.setMarkers = False
    sp = cv2.structured_light.SinusoidalPattern_create(params)
    three = [np.ascontiguousarray(images[i]) for i in (0, 4, 8)]
    t_cv = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        wrapped, shadow = sp.computePhaseMap(three)
        sp.unwrapPhaseMap(wrapped, (w, h), shadowMask=shadow)  # timed: part of its decoding
        t_cv.append(time.perf_counter() - t0)
    wrapped = np.asarray(wrapped, np.float64)
    both = maps.valid & (np.asarray(shadow) > 0)
    ours_phase = 2 * np.pi * maps.column / layout.period
    best = None
    for sign in (1.0, -1.0):
        d = np.exp(1j * (sign * wrapped[both] - ours_phase[both]))
        r = np.angle(d * np.conj(np.mean(d) / abs(np.mean(d))))
        rms = float(np.sqrt(np.mean(r ** 2)))
        best = rms if best is None else min(best, rms)
    return {
        "view": "SLMaster plaque (real), 1280 x 1024, 18 images", "camera_rays_once_s": t_rays,
        "ours_time_s_min": min(t_all), "ours_time_s_median": statistics.median(t_all), "ours_cpu_s_min": min(cpu),
        "ours_decode_s_min": min(t_dec), "ours_triangulate_s_min": min(t_tri),
        "ours_valid_pixels": int(maps.valid.sum()), "ours_points": int(cloud.stats["points"]),
        "ours_phase_noise_rad": maps.phase_noise,
        "opencv_psp3_time_s_min": min(t_cv), "opencv_psp3_time_s_median": statistics.median(t_cv),
        "opencv_lit_pixels": int((np.asarray(shadow) > 0).sum()),
        "opencv_points": None,
        "opencv_wrapped_vs_ours_rms_rad": best,
        "note": "OpenCV's phase is relative (spatial unwrapping, no projector correspondence): it cannot "
                "triangulate this view without our Gray-code decoding",
    }


def run_graycode_frame(repeat):
    """A whole-frame Gray code with rows: decode (sub-pixel columns) and triangulate, timed."""
    from rig.graycode import graycode_patterns
    from rig.scanning import graycode_maps
    from rig.triangulate import _cached_rays
    from sim.rigs import LAYOUTS, chessboard_albedo, flat_board, rig_at
    from sim.structured_light_sim import real_rig_optics

    distance = 3600.0
    rig = rig_at(distance, 620.0, camera_fov_mm=800.0, projector_fov_mm=1500.0, direction=LAYOUTS["above"])
    V, F, _ = flat_board(rig, distance, 1100.0, 900.0, tilt_deg=20.0)
    sim = StructuredLightSim(V, F, rig, real_rig_optics(focus_mm=distance, aperture_px=3.0),
                             albedo=chessboard_albedo(rig, distance, 100.0, tilt_deg=20.0))
    images = sim.render_sequence(graycode_patterns(rig.projector.size), 0.0, rng=np.random.default_rng(0))
    _cached_rays(rig)
    t_dec, t_tri, t_all, cpu = [], [], [], []
    for _ in range(repeat):
        c0 = time.process_time()
        t0 = time.perf_counter()
        maps = graycode_maps(images, rig.projector.size)
        t1 = time.perf_counter()
        cloud = triangulate(maps, rig)
        t2 = time.perf_counter()
        cpu.append(time.process_time() - c0)
        t_dec.append(t1 - t0)
        t_tri.append(t2 - t1)
        t_all.append(t2 - t0)
    return {"view": f"Gray code with rows (simulated), {rig.camera.size[0]} x {rig.camera.size[1]}, "
                    f"{len(images)} images, projector above at 3.6 m",
            "time_s_min": min(t_all), "time_s_median": statistics.median(t_all), "cpu_s_min": min(cpu),
            "decode_s_min": min(t_dec),
            "triangulate_s_min": min(t_tri), "valid_pixels": int(maps.valid.sum()),
            "points": int(cloud.stats["points"]),
            "depth_axis": cloud.stats.get("depth")}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="ring", help="sample object (ring, vase, dome)")
    ap.add_argument("--angle", type=float, default=0.6, help="turntable angle, radians")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    rig = default_rig()
    V, F = sample_object(args.object)
    optics = SimOptics()
    sim = StructuredLightSim(V, F, rig, optics)
    t0 = time.perf_counter()
    truth = sim.truth(args.angle)
    t_truth = time.perf_counter() - t0
    t0 = time.perf_counter()
    from rig.triangulate import _cached_rays

    _cached_rays(rig)  # pixel rays and per-pixel start: once per rig, excluded from the per-view times
    t_rays = time.perf_counter() - t0
    seq = PhaseShiftSequence(rig.projector.size, steps=4, gamma=optics.projector_gamma)
    t0 = time.perf_counter()
    images = sim.render_sequence(phase_patterns(seq), args.angle, rng=rng)
    t_render = time.perf_counter() - t0
    real = run_real(args.repeat) if os.path.isdir(PLAQUE) else None
    gray = run_graycode_frame(args.repeat)
    result = {
        "real_view": real,
        "graycode_frame": gray,
        "load_average": os.getloadavg()[0],
        "camera": list(rig.camera.size), "object": args.object, "lit_fraction": float(truth.lit.mean()),
        "sim_truth_s": t_truth, "sim_render_12_s": t_render, "camera_rays_once_s": t_rays,
        "ours": run_ours(images, seq, rig, truth, args.repeat),
        "opencv_sinusoidal": run_opencv(sim, rig, args.angle, truth, args.repeat, rng, gamma_precorrect=False),
        "opencv_sinusoidal_precorrected": run_opencv(sim, rig, args.angle, truth, args.repeat, rng,
                                                     gamma_precorrect=True),
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    if real is not None:
        print(f"{real['view']}: ours {real['ours_time_s_min']:.3f} s min, {real['ours_time_s_median']:.3f} s median, "
              f"CPU {real['ours_cpu_s_min']:.3f} s (decode {real['ours_decode_s_min']:.3f} + triangulate {real['ours_triangulate_s_min']:.3f}; rays once "
              f"{real['camera_rays_once_s']:.2f} s), {real['ours_points']} points of {real['ours_valid_pixels']} decoded, "
              f"phase noise {real['ours_phase_noise_rad']:.4f} rad")
        print(f"{'':10s}OpenCV SinusoidalPattern PSP (3 of the 12 shifts): {real['opencv_psp3_time_s_min']:.3f} s min, "
              f"{real['opencv_lit_pixels']} lit pixels, wrapped phase vs ours {real['opencv_wrapped_vs_ours_rms_rad']:.4f} "
              f"rad RMS; relative phase only, so no points")
    print(f"{gray['view']}: {gray['time_s_min']:.3f} s min, {gray['time_s_median']:.3f} s median, CPU "
          f"{gray['cpu_s_min']:.3f} s (decode "
          f"{gray['decode_s_min']:.3f} + triangulate {gray['triangulate_s_min']:.3f}), {gray['points']} points of "
          f"{gray['valid_pixels']} decoded")
    print(f"one view, camera {rig.camera.size[0]}x{rig.camera.size[1]}, object {args.object}, "
          f"lit {100 * result['lit_fraction']:.1f}% of pixels")
    print(f"simulator: truth {t_truth:.2f} s, 12 images {t_render:.2f} s; per-rig triangulation tables (once) "
          f"{t_rays:.2f} s; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for key in ("ours", "opencv_sinusoidal", "opencv_sinusoidal_precorrected"):
        r = result[key]
        extra = f" (decode {r['decode_s_min']:.3f} + triangulate {r['triangulate_s_min']:.3f})" if key == "ours" else ""
        print(f"{key:32s} {r['images']:2d} images  time min {r['time_s_min']:.3f} s median {r['time_s_median']:.3f} s"
              f"{extra}; CPU {r['cpu_s_min']:.3f} s")
        cr = "n/a" if r["column_rms_px"] is None else f"{r['column_rms_px']:.4f}"
        pr = "n/a" if r["point_rms_mm"] is None else f"{r['point_rms_mm']:.4f}"
        print(f"{'':32s} valid {r['valid_pixels']}  phase RMS {r['wrapped_phase_rms_rad']:.4f} rad  "
              f"unwrap errors {r['unwrap_errors']}  column RMS {cr} px  points {r['points']}  point RMS {pr} mm")


if __name__ == "__main__":
    main()
