"""``rig run --object MESH --sim``: capture to cut, end to end, as one job."""
from __future__ import annotations

from ._common import add_station_options, open_store, print_json, reporter, station_config


def job_flags(names=None):
    """The declared job parameters with a ``rig run`` option, in the stages' order (the job's own
    last); ``names``: only those."""
    from rig.stages import PARAMS, STAGES

    staged = [p for s in STAGES for p in s.params]
    ordered = list(dict.fromkeys([*staged, *(p for p in PARAMS if p not in staged)]))
    return [p for p in ordered if (p.flag or p.switches) and (names is None or p.name in names)]


def add_job_options(parser) -> None:
    """The options of a job that `rig run` and `rig demo` share, one per declared parameter
    (:data:`rig.stages.PARAMS`; None: the station default)."""
    from rig.stages.param import add_flag

    g = parser.add_argument_group("job")
    g.add_argument("--name", metavar="JOB", help="job id (a folder name; default: a time stamp)")
    for p in job_flags():
        add_flag(g, p, from_config=True)


def job_overrides(args) -> dict:
    """The job parameters the options set (None: not given), by their declared names."""
    return {p.name: getattr(args, p.name) for p in job_flags()}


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

    config = station_config(args)
    # every value checked before the job store is opened: a bad one leaves nothing behind
    params = job_params(config, object_path=args.object, sim=args.sim, **job_overrides(args))
    _, store = open_store(args)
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
