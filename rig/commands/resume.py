"""``rig resume JOB``: finish a job; redo no stage that is complete.

A job left in a working state by a process that died (a crash, SIGKILL, power cut) or left in
fault is reset first; every stage whose record says done with unchanged parameters and whose
artifacts match their checksums is skipped. A cut resumes inside its G-code, from the first line
that was sent but is not known to have run (it says which and why).

``--from STAGE`` with changed job options re-runs from that stage: ``rig resume JOB --from foliate
--strips 20``.
"""
from __future__ import annotations

from rig.stages import STAGE_NAMES

from ._common import add_nest_options, add_station_options, open_job_arg, print_json, ratio_or_off, reporter


def register(subparsers) -> None:
    p = subparsers.add_parser("resume", help="finish a job (after a crash, abort or fault); redo nothing done",
                              description='Finish a job (after a crash, an abort or a fault); redo no stage that is complete. A cut resumes inside its G-code and says from which line and why.')
    p.add_argument("job", metavar="JOB", help="job id or job folder")
    p.add_argument("--from", dest="from_stage", choices=STAGE_NAMES, help="re-run from this stage")
    g = p.add_argument_group("changed job options (with --from, or they re-run the stages they affect)")
    g.add_argument("--views", type=int, metavar="K")
    g.add_argument("--strips", type=int, metavar="N")
    g.add_argument("--strips-v", type=int, metavar="M")
    g.add_argument("--width", type=float, metavar="MM")
    g.add_argument("--size", type=float, metavar="MM")
    g.add_argument("--min-width", type=float, metavar="MM")
    g.add_argument("--even-widths", type=ratio_or_off, metavar="RATIO")
    g.add_argument("--target-vertices", type=int, metavar="N")
    g.add_argument("--sheet", metavar="PRESET")
    g.add_argument("--material", metavar="NAME")
    add_nest_options(g)
    g.add_argument("--port", metavar="URL", help="GRBL controller to cut on (if it moved; 'sim': the emulator)")
    cut = g.add_mutually_exclusive_group()
    cut.add_argument("--cut", dest="cut", action="store_const", const=True,
                     help="cut a job that was run with --no-cut")
    cut.add_argument("--no-cut", dest="cut", action="store_const", const=False, help="stop at ready_to_cut")
    add_station_options(p, sim=False)
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.pictures import ensure_pictures
    from rig.report import job_summary, print_summary
    from rig.station import Station

    config, store, job = open_job_arg(args, args.job)
    changes = {"views": args.views, "strips": args.strips, "strips_v": args.strips_v,
               "width_mm": args.width, "size_mm": args.size, "min_width_mm": args.min_width,
               "even_widths": args.even_widths,
               "target_vertices": args.target_vertices,
               "port": args.port, "cut": args.cut, "nest": args.nest,
               "nest_seconds": args.nest_seconds}
    if args.sheet:
        sheet = config.sheet(args.sheet)
        changes.update(sheet=sheet.size, margin=sheet.margin, spacing=sheet.spacing)
    if args.material:
        changes["material"] = config.material(args.material)
    rep = reporter(args)
    station = Station(config, store, rep)
    rep.message(f"job {job.id}: {job.state.value}, resuming")
    results = station.run(job, from_stage=args.from_stage, changes=changes, resume=True)
    pictures = ensure_pictures(job, say=rep.message)
    summary = job_summary(job, results, pictures)
    if args.json:
        print_json(summary)
    else:
        print_summary(summary)
    return 0
