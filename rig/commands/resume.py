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

from rig.stages.param import add_flag

from ._common import add_station_options, open_job_arg, print_json, reporter
from .run import job_flags

#: The job parameters `rig resume` may change (the port: if the controller moved; 'sim': the emulator).
CHANGEABLE = ("views", "strips", "strips_v", "width_mm", "size_mm", "min_width_mm", "even_widths",
              "target_vertices", "sheet_preset", "material_preset", "nest", "nest_seconds", "port", "cut")


def register(subparsers) -> None:
    p = subparsers.add_parser("resume", help="finish a job (after a crash, abort or fault); redo nothing done",
                              description='Finish a job (after a crash, an abort or a fault); redo no stage that is complete. A cut resumes inside its G-code and says from which line and why.')
    p.add_argument("job", metavar="JOB", help="job id or job folder")
    p.add_argument("--from", dest="from_stage", choices=STAGE_NAMES, help="re-run from this stage")
    g = p.add_argument_group("changed job options (with --from, or they re-run the stages they affect)")
    for param in job_flags(CHANGEABLE):
        add_flag(g, param)
    add_station_options(p, sim=False)
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.pictures import ensure_pictures
    from rig.report import job_summary, print_summary
    from rig.station import Station

    config, store, job = open_job_arg(args, args.job)
    changes = {p.name: getattr(args, p.name) for p in job_flags(CHANGEABLE)}
    sheet_name, material_name = changes.pop("sheet_preset"), changes.pop("material_preset")
    if sheet_name:
        sheet = config.sheet(sheet_name)
        changes.update(sheet=sheet.size, margin=sheet.margin, spacing=sheet.spacing)
    if material_name:
        changes["material"] = config.material(material_name)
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
