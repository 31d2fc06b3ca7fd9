"""Benchmark: 8 turntable views of about a million points each merged into a 50,000-vertex mesh.

    .venv/bin/python bench/mesh.py [--object blob|torus] [--views 8] [--target-vertices 50000]
                                   [--rays 1280x1024] [--keep DIR] [--json]

1. A virtual turntable scan (``tests/geometry/virtual_scan.py``: ray casting a known mesh about
   150 mm across from 400 mm, 0.03 mm depth noise, 0.2% outliers, turntable angle errors up to
   2 degrees) is written as a job: ``views/NN/cloud.ply`` with normals and colours and
   ``pose.json``, as ``rig scan`` writes them. Not timed.
2. ``rig.meshing.mesh_job`` runs on that job in a child process, so that its peak memory
   (``ru_maxrss``) is the merge's alone. Timed: the whole stage, reading the PLYs included;
   target under 60 s. The per-stage timings come from mesh.json; the child's CPU time and the
   load average are printed too, because the wall time on a shared machine says little.
3. The result against the truth: distance of the mesh to the true surface (mean, 95th percentile),
   coverage of the area the views saw, topology, triangle quality.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from geometry.mesh_io import read_mesh, write_ply  # noqa: E402
from tests.geometry import virtual_scan as vs  # noqa: E402

CHILD = """
import json, sys, time
from rig.meshing import mesh_job
t = time.perf_counter()
summary = mesh_job(sys.argv[1], target_vertices=int(sys.argv[2]))
summary["wall_s"] = time.perf_counter() - t
print(json.dumps({k: summary[k] for k in ("topology", "quality", "timings_s", "wall_s", "voxel_mm",
                                          "edge_mm", "points_merged", "registration", "reconstruction",
                                          "closed", "self_intersecting_faces")}, default=float))
"""


def make_object(name):
    if name == "torus":
        V, F = vs.torus(R=52.0, r=21.0, nu=400, nv=160)
    else:
        V, F = vs.blob(radius=75.0, subdivisions=6)
    return vs.on_turntable((V, F))


def write_views(job, views):
    """The scanner's layout: binary PLY with normals and 8-bit colours, pose.json beside it."""
    for k, view in enumerate(views):
        d = job / "views" / f"{k:02d}"
        d.mkdir(parents=True, exist_ok=True)
        write_ply(d / "cloud.ply", view["points"], np.zeros((0, 3), np.int64), vertex_colors=view["colors"],
                  normals=view["normals"])
        (d / "pose.json").write_text(json.dumps({"view": k, "angle_rad": float(view["angle"]),
                                                 "camera_center_obj": [float(x) for x in view["camera"]]}))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", choices=("blob", "torus"), default="blob")
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--target-vertices", type=int, default=50000)
    ap.add_argument("--rays", default="1440x1080", help="camera image size WxH")
    ap.add_argument("--focal", type=float, default=3400.0, help="focal length in pixels")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", metavar="DIR", help="write the job here (and keep it) instead of a temporary folder")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    width, height = (int(x) for x in args.rays.lower().split("x"))

    V, F = make_object(args.object)
    elevations = (30.0,) if args.object == "blob" else (35.0, -35.0)
    t0 = time.perf_counter()
    views, seen = vs.scan(V, F, views=args.views, rng=np.random.default_rng(args.seed), elevations_deg=elevations,
                          width=width, height=height, f=args.focal, distance=400.0)
    scan_s = time.perf_counter() - t0
    counts = [len(v["points"]) for v in views]
    with tempfile.TemporaryDirectory() as tmp:
        job = Path(args.keep) if args.keep else Path(tmp) / "job"
        write_views(job, views)
        del views
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-c", CHILD, str(job), str(args.target_vertices)], cwd=ROOT,
                              capture_output=True, text=True)
        stage_s = time.perf_counter() - t0
        if done.returncode != 0:
            sys.stderr.write(done.stderr)
            return done.returncode
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        peak_mb = usage.ru_maxrss / 1024.0
        cpu_s = usage.ru_utime + usage.ru_stime
        summary = json.loads(done.stdout)
        Vm, Fm = read_mesh(job / "mesh.ply")
    d = vs.distances_to(V, F, vs.surface_samples(Vm, Fm))
    result = {
        "object": args.object, "views": args.views, "points_per_view": counts,
        "points_total": int(sum(counts)), "scan_s": round(scan_s, 2),
        "stage_s": round(stage_s, 2), "merge_s": round(summary["wall_s"], 2), "target_s": 60.0,
        "cpu_s": round(cpu_s, 2), "load_average": [round(x, 2) for x in os.getloadavg()],
        "peak_memory_mb": round(peak_mb, 1), "timings_s": summary["timings_s"],
        "voxel_mm": summary["voxel_mm"], "edge_mm": summary["edge_mm"], "points_merged": summary["points_merged"],
        "poisson_depth": summary["reconstruction"]["depth"],
        "distance_mean_mm": float(d.mean()), "distance_p95_mm": float(np.percentile(d, 95)),
        "coverage": vs.coverage(V, F, seen, Vm, Fm), "topology": summary["topology"],
        "quality": summary["quality"], "registration_rmse_mm": summary["registration"]["rmse_mm"],
        "closed": summary["closed"], "self_intersecting_faces": summary["self_intersecting_faces"],
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        t = result["topology"]
        print(f"{args.views} views, {result['points_total'] / 1e6:.2f} M points "
              f"({min(counts) / 1e3:.0f}k-{max(counts) / 1e3:.0f}k per view), object {args.object}")
        print(f"mesh stage: {result['stage_s']:.1f} s (target < 60 s), {cpu_s:.1f} s of CPU, peak memory "
              f"{peak_mb:.0f} MB; load average {result['load_average'][0]:.1f} on {os.cpu_count()} cores")
        print("  " + ", ".join(f"{k} {v:.1f} s" for k, v in result["timings_s"].items()))
        print(f"  voxel {result['voxel_mm']:.2f} mm, {result['points_merged']} merged points, Poisson depth "
              f"{result['poisson_depth']}, edge {result['edge_mm']:.2f} mm")
        print(f"mesh: {t['vertices']} vertices, genus {t['genus']}, {t['boundaries']} boundaries; "
              f"{100 * result['quality']['share_all_angles_25']:.2f}% triangles with every angle >= 25 deg, "
              f"min angle {result['quality']['min_angle_deg']:.1f} deg")
        print(f"vs truth: mean {result['distance_mean_mm']:.3f} mm, p95 {result['distance_p95_mm']:.3f} mm, "
              f"coverage {100 * result['coverage']:.1f}% of the seen area; registration RMSE "
              f"{result['registration_rmse_mm']:.3f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
