"""``rig mesh``: merge scanned views (or any point clouds) into one remeshed triangle mesh.

    rig mesh JOB [--target-vertices N | --edge MM] [--closed | --open] [--json]
    rig mesh --clouds a.ply b.ply ... --out mesh.ply [--poses poses.json] [same options]

The first form reads ``JOB/views/*/cloud.ply`` and writes ``JOB/mesh.ply`` and ``JOB/mesh.json``;
the second writes ``mesh.ply`` and ``mesh.json`` beside it. A job of a jobs store (its id with
``--jobs``, or its folder) is meshed through the station: the stage and its parameters are recorded,
the later stages' records are cleared, and ``rig resume JOB`` goes on from the new mesh.
"""
from __future__ import annotations

from pathlib import Path

from geometry.errors import InputError

from ._common import print_json, reporter


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "mesh", help="merge the views' point clouds into a mesh (filter, register, Poisson, remesh)",
        description="Merge point clouds into one clean triangle mesh: outlier removal, turntable-prior "
                    "ICP with a pose graph (views in their camera frames, scanned without a turntable: "
                    "FPFH + RANSAC, then ICP and a pose graph), screened Poisson trimmed where no view "
                    "looked, isotropic remeshing and repair. Writes mesh.ply and mesh.json (topology, triangle quality, "
                    "registration figures, timings).")
    p.add_argument("job", nargs="?", metavar="JOB", help="job folder (or job id with --jobs) holding views/*/cloud.ply")
    p.add_argument("--clouds", nargs="+", metavar="PLY", help="merge these point clouds instead of a job's views")
    p.add_argument("--out", metavar="MESH.ply", help="output mesh for --clouds (mesh.json is written beside it)")
    p.add_argument("--poses", metavar="JSON", help="for --clouds: a list of poses, one per cloud, each "
                   "{\"transform\": 4x4 cloud-to-common frame, \"camera\": [x, y, z]} (default: "
                   "the clouds are already roughly aligned), or {\"frame\": \"camera\", \"camera\": "
                   "[0, 0, 0]} for clouds each in its own camera frame, merged by registration alone")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--target-vertices", type=int, metavar="N", help="vertices of the mesh (default 30000)")
    size.add_argument("--edge", type=float, metavar="MM", help="target edge length in mm instead")
    shape = p.add_mutually_exclusive_group()
    shape.add_argument("--closed", dest="closed", action="store_const", const=True,
                       help="close the surface (fills what the views did not see)")
    shape.add_argument("--open", dest="closed", action="store_const", const=False,
                       help="leave unseen regions open; close only small holes")
    p.add_argument("--jobs", metavar="DIR", help="jobs root, to name JOB by its id")
    p.add_argument("--config", metavar="FILE", help="station configuration (to find the jobs root)")
    p.add_argument("--json", action="store_true", help="print mesh.json's summary as JSON on standard output")
    p.set_defaults(func=run, closed=None)


def _store_job(args):
    """``(config, store, job)`` when ``args.job`` is a job of a jobs store (its id with --jobs, or
    its folder), None for a folder of views outside any store."""
    from rig.jobstore import DB_NAME

    from ._common import open_job_arg

    path = Path(args.job)
    if path.is_dir() and not (path.resolve().parent / DB_NAME).is_file():
        return None
    return open_job_arg(args, args.job)


def _mesh_store_job(args, config, store, job) -> dict:
    """The mesh stage of a job run on its own, through the station: recorded in the job, with the
    later stages' records cleared, so that ``rig resume`` goes on from this mesh (instead of
    finding the files changed behind its back and meshing again with the old parameters)."""
    from rig.station import Station

    if args.edge is not None:
        raise InputError("a job's mesh is sized by its vertex count, not --edge",
                         hint=f"rig mesh {args.job} --target-vertices N")
    rep = reporter(args)
    try:
        results = Station(config, store, rep).run(
            job, from_stage="mesh", changes={"target_vertices": args.target_vertices,
                                             "closed": args.closed}, stop_after="mesh")
        rep.message(f"job {job.id}: the new mesh is recorded; `rig resume {job.id}` goes on from it")
    finally:
        store.close()
    summary = dict(results[-1].summary)
    summary["mesh"] = str(job.dir / "mesh.ply")   # the stage ran in a staging folder
    return summary


def run(args) -> int:
    from rig import meshing

    if args.clouds and args.job:
        raise InputError("give either JOB or --clouds, not both")
    if not args.clouds and not args.job:
        raise InputError("nothing to merge", hint="rig mesh JOB, or rig mesh --clouds a.ply b.ply --out mesh.ply")
    if args.target_vertices is not None and args.target_vertices < 100:
        raise InputError(f"--target-vertices {args.target_vertices} is too few", hint="ask for at least 100")
    if args.edge is not None and not args.edge > 0:
        raise InputError(f"--edge must be a positive length in mm, not {args.edge}")
    options = dict(target_vertices=args.target_vertices, edge=args.edge, closed=args.closed)
    if args.clouds:
        if not args.out:
            raise InputError("--clouds needs --out MESH.ply")
        with reporter(args).stage("mesh") as progress:
            summary = meshing.mesh_clouds(args.clouds, args.out, poses_path=args.poses, progress=progress,
                                          **options)
    else:
        if args.poses or args.out:
            raise InputError("--poses and --out go with --clouds; a job writes JOB/mesh.ply")
        found = _store_job(args)
        if found is not None:
            summary = _mesh_store_job(args, *found)
        else:
            with reporter(args).stage("mesh") as progress:
                summary = meshing.mesh_job(Path(args.job), progress=progress, **options)
    if args.json:
        print_json(summary)
    else:
        print_summary(summary)
    return 0


def print_summary(summary: dict) -> None:
    t, q, r = summary["topology"], summary["quality"], summary["registration"]
    kind = "closed" if t["boundaries"] == 0 else f"open, {t['boundaries']} boundar{'y' if t['boundaries'] == 1 else 'ies'}"
    print(f"mesh: {summary['mesh']}")
    print(f"  {t['vertices']} vertices, {t['faces']} faces, genus {t['genus']}, euler {t['euler']} ({kind})")
    print(f"  triangles: min angle {q['min_angle_deg']:.1f} deg, {100 * q['share_all_angles_25']:.2f}% with "
          f"every angle >= 25 deg, {100 * q['share_obtuse']:.2f}% obtuse; edge {summary['edge_mm']:.2f} mm")
    pairs = r["pairs"]
    accepted = sum(1 for p in pairs if p["status"] == "accepted")
    rmse = "-" if r["rmse_mm"] is None else f"{r['rmse_mm']:.3f} mm"
    method = r.get("method", "turntable")
    if method == "none":
        print("  registration: none (a single view)")
    elif method == "free":
        print(f"  registration without a turntable: {accepted}/{len(pairs)} pairs accepted, RMSE {rmse}")
    else:
        worst = max((c["angle_deg"] for c in r["corrections"]), default=0.0)
        print(f"  registration: {accepted}/{len(pairs)} pairs accepted, RMSE {rmse}, "
              f"largest pose correction {worst:.2f} deg")
    for p in pairs:
        if p["status"] != "accepted":
            # a free pair has no prior to be corrected against: its relative turn is the figure
            turn = p["correction_deg"] if "correction_deg" in p else p.get("angle_deg")
            what = "correction" if "correction_deg" in p else "turn"
            turn = "-" if turn is None else f"{turn:.1f} deg"
            print(f"    views {p['source']:02d}-{p['target']:02d}: {p['status']} (overlap "
                  f"{100 * p['overlap']:.0f}%, {what} {turn})")
    if "frame" in summary:
        print(f"  frame: {summary['frame']}")
    print(f"  time: {summary['timings_s']['total']:.1f} s")
