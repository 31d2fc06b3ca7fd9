"""``rig run --object MESH --sim``: capture to cut, end to end, as one job."""
from __future__ import annotations

from ._common import add_nest_options, add_station_options, open_store, print_json, ratio_or_off, reporter


def add_job_options(parser) -> None:
    """The options of a job that `rig run` and `rig demo` share (None: the station default)."""
    g = parser.add_argument_group("job")
    g.add_argument("--name", metavar="JOB", help="job id (a folder name; default: a time stamp)")
    g.add_argument("--views", type=int, metavar="K", help="turntable positions to scan")
    g.add_argument("--strips", type=int, metavar="N", help="horizontal strips")
    g.add_argument("--strips-v", type=int, metavar="M", help="vertical strips")
    g.add_argument("--width", type=float, metavar="MM", help="target strip width (instead of counts)")
    g.add_argument("--size", type=float, metavar="MM", help="longest side of the woven object")
    g.add_argument("--min-width", type=float, metavar="MM",
                   help="narrowest strip, tips apart (default 3 mm, for paper; 0: no minimum)")
    g.add_argument("--even-widths", type=ratio_or_off, metavar="RATIO",
                   help="with a minimum width, a family's widest strips at most RATIO times its narrowest "
                        "(95th to 5th percentile), with twice the cut lines where the count cannot "
                        "(default 3; 0: off; see rig foliate --help)")
    g.add_argument("--target-vertices", type=int, metavar="N", help="vertices of the merged mesh")
    closed = g.add_mutually_exclusive_group()
    closed.add_argument("--closed", dest="closed", action="store_const", const=True,
                        help="close the merged surface (the unseen underside is filled in)")
    closed.add_argument("--open", dest="closed", action="store_const", const=False,
                        help="leave unseen regions open (default: decided by hole size)")
    g.add_argument("--sheet", metavar="PRESET", help="sheet preset of the station configuration")
    g.add_argument("--material", metavar="NAME", help="material preset of the station configuration")
    g.add_argument("--paper", choices=("a4", "letter"), help="print the sheets on paper: no laser cut")
    add_nest_options(g)
    g.add_argument("--no-cut", action="store_true", help="stop at ready_to_cut (cut later with rig resume)")
    g.add_argument("--port", metavar="URL", help="GRBL controller (pyserial URL); with --sim and no "
                   "--port (or --port sim) an emulator is started")
    g.add_argument("--check", action="store_true", help="run the G-code in GRBL's check mode ($C) first")
    g.add_argument("--seed", type=int, help="random seed of the simulators")
    g.add_argument("--camera-scale", type=float, metavar="F",
                   help="with --sim: shrink the simulated camera image by F (e.g. 0.5; default 1)")
    g.add_argument("--sim-time-scale", type=float, metavar="F",
                   help="with --sim and no --port: the emulated laser runs F times faster than real time "
                        "(default 50)")
    g.add_argument("--no-calibrate", action="store_true",
                   help="with --sim: scan with the simulator's true geometry instead of calibrating first")


def job_overrides(args) -> dict:
    return {
        "views": args.views, "strips": args.strips, "strips_v": args.strips_v, "width_mm": args.width,
        "size_mm": args.size, "min_width_mm": args.min_width, "even_widths": args.even_widths,
        "target_vertices": args.target_vertices,
        "closed": args.closed,
        "sheet_preset": args.sheet,
        "material_preset": args.material, "paper": args.paper, "nest": args.nest,
        "nest_seconds": args.nest_seconds, "cut": False if args.no_cut else None,
        "port": args.port, "check": True if args.check else None, "seed": args.seed,
        "camera_scale": args.camera_scale, "sim_time_scale": args.sim_time_scale, "sim_calibration": "truth" if args.no_calibrate else None,
    }


def register(subparsers) -> None:
    p = subparsers.add_parser("run", help="capture to cut: scan, mesh, foliate, lay out and cut one object",
                              description="Run one job from capture to cut. Exit codes: docs/STATION.md.")
    p.add_argument("--object", required=True, metavar="MESH",
                   help="the object (PLY/OBJ/OFF/STL); with --sim the simulated rig scans it")
    add_station_options(p)
    add_job_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.station import job_params

    config, store = open_store(args)
    params = job_params(config, object_path=args.object, sim=args.sim, **job_overrides(args))
    return run_new_job(args, config, store, params)


def run_new_job(args, config, store, params) -> int:
    """Create the job, run it, collect the pictures, print the summary; shared with `rig demo`."""
    from rig.pictures import ensure_pictures
    from rig.report import job_summary, print_summary
    from rig.station import Station

    rep = reporter(args)
    station = Station(config, store, rep)
    job = station.new_job(params, args.name)
    rep.message(f"job {job.id}: {job.dir}")
    results = station.run(job)
    pictures = ensure_pictures(job, say=rep.message)
    summary = job_summary(job, results, pictures)
    if args.json:
        print_json(summary)
    else:
        print_summary(summary)
    return 0
