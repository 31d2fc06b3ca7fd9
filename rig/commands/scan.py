"""``rig scan --sim --object MESH --views K --out JOB [--json]``: turntable views to point clouds.

Writes ``JOB/views/NN/cloud.ply`` (mm, the object's frame; the camera frame for one view or a rig
without a turntable), ``maps.npz``, ``pose.json``, ``quality.png`` (why each pixel did or did not
become a point) and ``JOB/scan.json``. Without ``--sim`` the camera and projector named in the
station configuration are used, with its calibration file unless ``--calibration`` is given;
``--captures`` decodes a recording instead (ours, OpenCV's Gray-code layout, SLMaster's).
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np

from geometry.errors import InputError

from rig.stages.param import add_flag
from rig.stages.scan import CYCLES, GAMMA, SEQUENCE, STEPS

from ._common import print_json, reporter


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "scan", help="scan an object on the turntable into per-view point clouds",
        description="Capture K turntable views with multi-frequency phase shifting, decode and triangulate "
                    "them: JOB/views/NN/cloud.ply in millimetres in the object's frame (with --sim: the "
                    "mesh's own coordinates), and JOB/scan.json with per-view figures.")
    p.add_argument("--sim", action="store_true", help="use the simulated camera, projector and turntable")
    p.add_argument("--object", metavar="MESH",
                   help="with --sim: the object to scan (.ply/.obj/.off/.stl in mm, or sample:ring, "
                        "sample:vase, sample:dome)")
    p.add_argument("--views", type=int, default=8, metavar="K", help="turntable positions (default 8)")
    p.add_argument("--out", required=True, metavar="JOB", help="job folder to write into")
    p.add_argument("--calibration", metavar="FILE",
                   help="calibration.json (default: with --sim the simulator's truth; otherwise the "
                        "station configuration's [calibration] file)")
    p.add_argument("--config", metavar="FILE", help="station configuration (real devices)")
    p.add_argument("--captures", metavar="PATTERN",
                   help="decode a recorded capture instead of using devices: an image sequence such as "
                        "'DIR/frame_%%04d.png' (from 0 or 1), a folder of images or a glob; --sequence says what it "
                        "holds (needs --calibration)")
    p.add_argument("--save-captures", metavar="DIR", help="also write every captured frame into DIR, in order")
    p.add_argument("--settle", type=float, default=0.15, metavar="S",
                   help="real projector: seconds to wait after each pattern before capturing (default 0.15)")
    # the sequence's options are the scan stage's declarations (rig.stages.scan), as `rig run`'s
    for param in (SEQUENCE, STEPS, CYCLES):
        add_flag(p, param, default=param.default)
    p.add_argument("--rows", action="store_true",
                   help="phase: also capture rows (horizontal fringes), so that the fringes run both ways")
    p.add_argument("--triangulation", choices=("plane", "ray"), default="plane",
                   help="camera ray against the projector column (default) or midpoint of both rays (--rows)")
    add_flag(p, GAMMA, default=GAMMA.default)
    p.add_argument("--exposures", metavar="MS[,MS...]",
                   help="capture each view at these exposures (ms) and fuse them per pixel")
    p.add_argument("--camera-scale", type=float, metavar="S",
                   help="with --sim: shrink the simulated camera image by S (e.g. 0.5) for a quick scan")
    p.add_argument("--fit", type=float, metavar="MM", help="with --sim: scale the object to this longest side")
    p.add_argument("--turntable-error", type=float, default=0.0, metavar="DEG",
                   help="with --sim: turntable positioning error, degrees RMS")
    p.add_argument("--seed", type=int, default=0, help="with --sim: random seed (default 0)")
    p.add_argument("--no-maps", action="store_true", help="do not write the decoded maps (maps.npz)")
    p.add_argument("--force", action="store_true", help="replace an earlier scan in JOB")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on standard output")
    p.set_defaults(func=run)


def _exposures(text):
    if not text:
        return None
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"--exposures must be numbers in ms separated by commas, got {text!r}") from None
    if not values or any(not v > 0 for v in values):
        raise InputError(f"--exposures must be positive milliseconds, got {text!r}")
    return values


def run(args) -> int:
    from rig.scanning import scan_job

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError("the job folder is a file", path=out, hint="give a folder for --out")
    if (out / "scan.json").exists() and not args.force:
        raise InputError("this job already has a scan", path=out / "scan.json",
                         hint="use another --out folder, or --force to replace it")
    if args.captures and args.sim:
        raise InputError("--captures replays a recording: leave out --sim")
    if args.captures and not args.calibration:
        raise InputError("--captures needs --calibration FILE (the rig the recording was made with)")
    if args.sim and not args.object:
        raise InputError("--sim needs --object MESH (a mesh file in mm, or sample:ring)")
    if args.camera_scale is not None and not 0.05 <= args.camera_scale <= 1:
        raise InputError(f"--camera-scale must be between 0.05 and 1, got {args.camera_scale}")
    if args.calibration and not Path(args.calibration).is_file():
        raise InputError("calibration file not found", path=args.calibration, hint="run `rig calibrate` first")
    calibration = args.calibration
    if not args.sim and calibration is None:
        from rig.config import load_config

        calibration = load_config(args.config).calibration_file
        if not Path(calibration).is_file():
            raise InputError("calibration file not found", path=calibration,
                             hint="run `rig calibrate`, or give --calibration FILE")
    out.parent.mkdir(parents=True, exist_ok=True)
    # Scan into a temporary folder beside the job and move the result in only when it is complete,
    # so a failed or interrupted scan never leaves half a scan in the job.
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.scan-", dir=out.parent))
    try:
        with reporter(args).stage("scan") as progress:
            summary = scan_job(tmp, args.object, views=args.views, calibration=calibration, sim=args.sim,
                               rng=np.random.default_rng(args.seed), progress=progress, steps=args.steps,
                               rows=args.rows, gamma=args.gamma, exposures=_exposures(args.exposures),
                               camera_scale=args.camera_scale, fit_mm=args.fit,
                               turntable_error_deg=args.turntable_error, save_maps=not args.no_maps,
                               config_path=args.config, settle_s=args.settle, patterns=args.sequence,
                               save_captures=args.save_captures, triangulation=args.triangulation,
                               recording=args.captures, cycles=args.cycles)
        out.mkdir(parents=True, exist_ok=True)
        if (out / "views").exists():
            shutil.rmtree(out / "views")
        (tmp / "views").rename(out / "views")
        (tmp / "scan.json").replace(out / "scan.json")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        print_json(summary)
    else:
        _print_summary(summary, out)
    return 0


def _print_summary(summary: dict, out: Path) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    table = Table(title=f"scan: {len(summary['views'])} views, {summary['points_total']} points "
                        f"({'camera frame' if summary['frame'] == 'camera' else 'turntable frame'})")
    cols = ["view", "angle", "points", "decoded", "phase noise (mrad)", "lost to", "seconds"]
    with_truth = summary.get("truth_rms_mm") is not None
    if with_truth:
        cols.append("RMS vs truth (mm)")
    for c in cols:
        table.add_column(c, justify="right")
    for v in summary["views"]:
        lost = {k: n for k, n in v["pixels"].items() if k not in ("unlit", "point") and n}
        worst = max(lost, key=lost.get) if lost else None
        row = [str(v["view"]), "-" if v["angle_deg"] is None else f"{v['angle_deg']:.1f}", str(v["points"]),
               f"{100 * v['valid_fraction']:.1f}%",
               "-" if v["phase_noise_rad"] is None else f"{1000 * v['phase_noise_rad']:.1f}",
               "-" if worst is None else f"{worst.replace('_', ' ')} {lost[worst]}",
               f"{sum(v['timings_s'].values()):.2f}"]
        if with_truth:
            row.append("-" if v.get("truth_rms_mm") is None else f"{v['truth_rms_mm']:.4f}")
        table.add_row(*row)
    console.print(table)
    if summary.get("gamma_note"):
        console.print(f"gamma: {summary['gamma_note']}")
    console.print(f"wrote {out / 'views'} (cloud.ply, pose.json, quality.png per view) and {out / 'scan.json'} "
                  f"in {summary['timings_s']['total']:.1f} s")
