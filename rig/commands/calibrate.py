"""``rig calibrate``: camera, projector and turntable from board captures (or the simulated rig).

    rig calibrate --captures 'DIR/capture_*' --sequence opencv-graycode --projector-size 1024x768 \\
                  --board chessboard --board-corners 9x7 --square 15 --out calibration.json [--json]
    rig calibrate --sim --out calibration.json [--json]
    rig calibrate --import caliInfo.yml --projector-size 1920x1024 --out calibration.json

Each capture folder holds one board pose's images in sequence order (sorted by name). Turntable
views (the board standing on the turntable at several angles) come with ``--turntable-captures``.
``--import`` converts another tool's calibration (SLMaster's ``caliInfo.yml``) into ours.

"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from geometry.errors import InputError

from ._common import print_json, reporter


def _size(text: str, what: str) -> tuple:
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise InputError(f"{what} must look like WIDTHxHEIGHT (e.g. 1024x768), got {text!r}") from None
    if w < 2 or h < 2:
        raise InputError(f"{what} must be at least 2x2, got {text!r}")
    return w, h


def _angles(text):
    if not text:
        return None
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"--turntable-angles must be degrees separated by commas, got {text!r}") from None


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate", help="calibrate camera, projector and turntable from board captures",
        description="Camera intrinsics from a printed board, the projector as an inverse camera (board corners "
                    "carried to the projector by local homographies of the decoded structured light), a joint "
                    "refinement, and the turntable axis from board views at several turntable angles. Writes "
                    "one CALIB file (JSON) that `rig scan` reads.")
    p.add_argument("--captures", nargs="+", metavar="GLOB",
                   help="capture folders, one board pose each (quote globs: 'DIR/capture_*')")
    p.add_argument("--turntable-captures", nargs="+", metavar="GLOB",
                   help="capture folders of the board standing on the turntable at several angles, in angle order")
    p.add_argument("--turntable-angles", metavar="DEG[,DEG...]",
                   help="commanded angles of the turntable captures (default: capture.json in each folder, "
                        "else fitted)")
    p.add_argument("--sequence", choices=("opencv-graycode", "phase"), default="opencv-graycode",
                   help="what was projected: OpenCV's GrayCodePattern then white and black (default), or phase "
                        "shifting with rows (sequence.json in each folder, else the default 4-step sequence)")
    p.add_argument("--projector-size", metavar="WxH", help="projector resolution, e.g. 1024x768")
    p.add_argument("--board", choices=("chessboard", "charuco"), default="chessboard", help="board kind")
    p.add_argument("--board-corners", default="9x7", metavar="COLSxROWS", help="inner corners (default 9x7)")
    p.add_argument("--square", type=float, default=None, metavar="MM", help="square side in millimetres")
    p.add_argument("--board-margin", type=float, default=None, metavar="MM",
                   help="white border around the squares (default one square); the turntable views assume "
                        "the board stands on the table on this border's outer edge")
    p.add_argument("--white-threshold", type=float, default=5.0, metavar="V",
                   help="Gray code: smallest pattern/inverse difference, grey levels (default 5, as OpenCV)")
    p.add_argument("--black-threshold", type=float, default=10.0, metavar="V",
                   help="Gray code: smallest white/black difference, grey levels (default 10; OpenCV's 40 "
                        "loses the board's black squares)")
    p.add_argument("--out", required=True, metavar="CALIB", help="calibration file to write (.json)")
    p.add_argument("--export", metavar="FILE",
                   help="also write the calibration in OpenCV FileStorage format (.yml, .yaml or .xml)")
    p.add_argument("--import", dest="import_file", metavar="FILE",
                   help="convert another tool's calibration instead of calibrating: SLMaster's caliInfo.yml "
                        "(OpenCV FileStorage with M1, D1, S, M4, D4, Rlp, Tlp; needs --projector-size)")
    p.add_argument("--sim", action="store_true", help="calibrate the simulated rig (boards rendered at several poses)")
    p.add_argument("--seed", type=int, default=0, help="with --sim: random seed (default 0)")
    p.add_argument("--camera-scale", type=float, default=None, metavar="S",
                   help="with --sim: shrink the simulated camera image by S (e.g. 0.5) for a quick run")
    p.add_argument("--write-captures", metavar="DIR",
                   help="with --sim: write the simulated captures in the real captures' layout to DIR and "
                        "calibrate from those files")
    p.add_argument("--json", action="store_true", help="print the result as JSON on standard output")
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.calibrating import calibrate_captures
    from rig.calibration import export_filestorage, read_calibration

    out = Path(args.out)
    if out.suffix.lower() != ".json":
        raise InputError(f"the calibration file must be .json, got {out.name!r}",
                         hint="use --export FILE.yml for OpenCV's FileStorage format")
    if out.exists() and out.is_dir():
        raise InputError("--out is a folder", path=out, hint="give a file name such as calibration.json")
    if args.export and Path(args.export).suffix.lower() not in (".yml", ".yaml", ".xml"):
        raise InputError(f"--export needs a .yml, .yaml or .xml name, got {args.export!r}")
    if args.import_file:
        if args.sim or args.captures or args.turntable_captures:
            raise InputError("--import converts a calibration file: leave out --sim and --captures")
        if not args.projector_size:
            raise InputError("--import needs --projector-size WxH: the projector's pattern size, which the file "
                             "does not hold (SLMaster's monocular rig: 1920x1024)")
        from rig.calibration import save_calibration
        from rig.slmaster import read_slmaster_calibration

        doc = read_slmaster_calibration(args.import_file, _size(args.projector_size, "--projector-size"))
        save_calibration(out, doc)
        if args.export:
            export_filestorage(doc, args.export)
        summary = {"calibration": str(out), "imported_from": doc["imported_from"], "camera_size": doc["camera_size"],
                   "projector_size": doc["projector_size"], "turntable": None}
        if args.json:
            print_json(summary)
        else:
            print(f"imported {args.import_file} into {out} (camera {doc['camera_size'][0]}x{doc['camera_size'][1]}, "
                  f"projector {doc['projector_size'][0]}x{doc['projector_size'][1]}, "
                  f"{doc['imported_from']['pose']}, no turntable axis: scans stay in the camera frame)")
        return 0
    if args.sim:
        if args.captures or args.turntable_captures:
            raise InputError("--sim renders its own captures: leave out --captures",
                             hint="use --write-captures DIR to keep them")
        if args.camera_scale is not None and not 0.1 <= args.camera_scale <= 1:
            raise InputError(f"--camera-scale must be between 0.1 and 1, got {args.camera_scale}")
        from rig.board import Board, parse_corners

        from rig.device_registry import open_backend

        board = Board(args.board, parse_corners(args.board_corners), args.square or 15.0, margin=args.board_margin)
        bench = open_backend("calibration_bench", "sim")  # the simulated rig renders the board
        with reporter(args).stage("calibrate") as progress:
            summary = bench.calibrate(out, rng=np.random.default_rng(args.seed), board=board, sequence=args.sequence,
                                      camera_scale=args.camera_scale or 1.0, capture_dir=args.write_captures,
                                      progress=progress)
    else:
        if not args.captures and not args.turntable_captures:
            raise InputError("give --captures 'DIR/capture_*' (or --sim for the simulated rig)")
        if not args.projector_size:
            raise InputError("--projector-size WxH is needed to decode the captures (e.g. 1024x768)")
        if args.square is None:
            raise InputError("--square MM is needed: the side of one board square in millimetres")
        if not args.square > 0:
            raise InputError(f"--square must be positive, got {args.square}")
        from rig.board import parse_corners

        with reporter(args).stage("calibrate") as progress:
            summary = calibrate_captures(
                args.captures or [], sequence=args.sequence, projector_size=_size(args.projector_size, "--projector-size"),
                board=args.board, board_corners=parse_corners(args.board_corners), square=args.square,
                board_margin=args.board_margin, out_path=out, turntable_dirs=args.turntable_captures or [],
                turntable_angles=_angles(args.turntable_angles), white_threshold=args.white_threshold,
                black_threshold=args.black_threshold, progress=progress)
    if args.export:
        export_filestorage(read_calibration(out), args.export)
        summary["export"] = str(args.export)
    for problem in summary.get("poses_skipped", []) + summary.get("corner_warnings", []):
        print(f"rig calibrate: warning: {problem}", file=sys.stderr)
    if summary.get("turntable") is None:
        print("rig calibrate: warning: no turntable views, so no turntable axis; `rig scan` of several "
              "turntable views needs one (add --turntable-captures); single views stay in the camera frame", file=sys.stderr)
    elif not summary["turntable"]["axis_points_up"]:
        print("rig calibrate: warning: with positive angles turning right-handed, the turntable axis points "
              "down: the turntable's angle direction is reversed", file=sys.stderr)
    if args.json:
        print_json(summary)
    else:
        _print_summary(summary)
    return 0


def _print_summary(summary: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    table = Table(title=f"calibration: {summary['poses']} poses, {summary['corners']} corners "
                        f"({summary['projector_corners']} in the projector)")
    for col in ("figure", "value"):
        table.add_column(col)
    table.add_row("camera RMS", f"{summary['camera_rms']:.3f} px")
    table.add_row("projector RMS", f"{summary['projector_rms']:.3f} px")
    table.add_row("stereo RMS", f"{summary['stereo_rms']:.3f} px")
    cam, proj = summary["camera"]["K"], summary["projector"]["K"]
    table.add_row("camera f, c", f"{cam[0][0]:.1f} {cam[1][1]:.1f} px, ({cam[0][2]:.1f}, {cam[1][2]:.1f})")
    table.add_row("projector f, c", f"{proj[0][0]:.1f} {proj[1][1]:.1f} px, ({proj[0][2]:.1f}, {proj[1][2]:.1f})")
    t = summary["t_proj_from_cam"]
    table.add_row("projector t", f"({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}) mm")
    if summary.get("turntable"):
        a = summary["turntable"]["axis_dir_cam"]
        table.add_row("turntable axis", f"({a[0]:.4f}, {a[1]:.4f}, {a[2]:.4f})")
    if "truth_errors" in summary:
        e = summary["truth_errors"]
        table.add_row("vs truth: focal", f"{100 * abs(e['camera']['fx_rel']):.3f}% cam, "
                                         f"{100 * abs(e['projector']['fx_rel']):.3f}% proj")
        table.add_row("vs truth: projector pose", f"{e['projector_translation_mm']:.3f} mm, "
                                                  f"{e['projector_rotation_deg']:.4f} deg")
        if "turntable_axis_deg" in e:
            table.add_row("vs truth: turntable axis", f"{e['turntable_axis_deg']:.4f} deg")
    console.print(table)
    if summary.get("calibration"):
        console.print(f"wrote {summary['calibration']}")
