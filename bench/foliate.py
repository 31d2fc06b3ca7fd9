"""Benchmark of the conformal core: seconds per stage and peak memory.

Cases: the paper's Sophie face (21,043 vertices; the paper took 35 s for the holomorphic form),
an 80,000-vertex genus-1 mesh (the paper: 130 s at 80,598 vertices) and a 1,000,000-vertex
genus-1 mesh, both tessellated tori of revolution with jittered vertices and random diagonals.
Targets on a 2-core machine: holomorphic form under 0.5 s, 2 s and 60 s, within 8 GB.

Each case runs in its own process so its peak resident memory (``ru_maxrss``) is its own.
Wall-clock seconds on a shared machine grow with its load (printed); ``cpu_holomorphic`` is the
process CPU time of the same stage, which the load inflates much less.

    .venv/bin/python bench/foliate.py                  # all cases
    .venv/bin/python bench/foliate.py --case sophie --repeat 3
    LEAFWEAVE_SOLVER=superlu .venv/bin/python bench/foliate.py --case torus80k
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT / ".." / "shared" / "data" / "meshes"
TARGETS = {"sophie": 0.5, "torus80k": 2.0, "torus1m": 60.0}
PAPER = {"sophie": 35.0, "torus80k": 130.0}


def tessellated_torus(n_vertices, R=3.0, r=1.0, seed=0):
    """Torus of revolution with about ``n_vertices`` vertices, jittered, random diagonals."""
    rng = np.random.default_rng(seed)
    nv = int(round(np.sqrt(n_vertices * r / R)))
    nu = int(round(n_vertices / nv))
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    s = (i + rng.uniform(-0.25, 0.25, i.shape)) / nu
    t = (j + rng.uniform(-0.25, 0.25, j.shape)) / nv
    theta, phi = 2 * np.pi * s.ravel(), 2 * np.pi * t.ravel()
    V = np.stack([(R + r * np.cos(phi)) * np.cos(theta), (R + r * np.cos(phi)) * np.sin(theta),
                  r * np.sin(phi)], 1)
    ci, cj = i.ravel(), j.ravel()

    def node(a, b):
        return (a % nu) * nv + (b % nv)

    v00, v10, v01, v11 = node(ci, cj), node(ci + 1, cj), node(ci, cj + 1), node(ci + 1, cj + 1)
    d = rng.random(len(ci)) < 0.5
    t1 = np.where(d[:, None], np.stack([v00, v10, v11], 1), np.stack([v00, v10, v01], 1))
    t2 = np.where(d[:, None], np.stack([v00, v11, v01], 1), np.stack([v10, v11, v01], 1))
    return V, np.concatenate([t1, t2]).astype(np.int64)


def run_case(name, repeat):
    """Run one case in this process; return its measurements."""
    from geometry.conformal import conformal_map
    from geometry.mesh_io import read_mesh
    from geometry.sparse_solve import backend

    t = time.perf_counter()
    corners = None
    if name == "sophie":
        index = json.loads((MESHES / "index.json").read_text())
        V, F = read_mesh(MESHES / index["sophie_quad"]["file"])
        corners = index["sophie_quad"]["corners"]
    else:
        V, F = tessellated_torus({"torus80k": 80_000, "torus1m": 1_000_000}[name])
    load = time.perf_counter() - t
    runs = []
    for _ in range(repeat):
        t = time.perf_counter()
        cm = conformal_map(V, F, corners=corners)
        wall = time.perf_counter() - t
        runs.append({**cm.info["timings_s"], "total": round(wall, 4),
                     "cpu_holomorphic": cm.info["cpu_s"]["holomorphic"]})
    best = min(runs, key=lambda r: r["holomorphic"])
    out = {"case": name, "vertices": int(len(V)), "faces": int(len(F)), "solver": backend(),
           "load_average": os.getloadavg()[0],
           "load_s": round(load, 3), "stages_s": best, "runs": len(runs),
           "holomorphic_all_s": [r["holomorphic"] for r in runs],
           "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
           "target_s": TARGETS[name], "paper_s": PAPER.get(name)}
    if cm.case == "torus":
        out["tau"] = cm.info["tau"]
    if cm.case == "quad":
        out["modulus"] = cm.info["modulus"]
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", choices=sorted(TARGETS), action="append",
                        help="run only this case (repeatable)")
    parser.add_argument("--repeat", type=int, default=1, help="runs per case; the fastest is kept")
    parser.add_argument("--json", metavar="FILE", help="also write the results to FILE")
    parser.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    cases = args.case or ["sophie", "torus80k", "torus1m"]
    if args.inner:
        print(json.dumps(run_case(cases[0], args.repeat)))
        return 0
    results = []
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    for name in cases:
        proc = subprocess.run([sys.executable, __file__, "--inner", "--case", name, "--repeat", str(args.repeat)],
                              capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            print(f"{name}: failed\n{proc.stderr}", file=sys.stderr)
            continue
        res = json.loads(proc.stdout.strip().splitlines()[-1])
        results.append(res)
        st = res["stages_s"]
        ok = "ok" if st["holomorphic"] <= res["target_s"] else "OVER TARGET"
        paper = f", paper {res['paper_s']:.0f} s" if res["paper_s"] else ""
        print(f"{name:9s} {res['vertices']:>9,d} vertices  holomorphic {st['holomorphic']:7.3f} s "
              f"(target {res['target_s']} s{paper}: {ok})  "
              + "  ".join(f"{k} {v:.3f}" for k, v in st.items() if k != "holomorphic")
              + f"  peak {res['peak_rss_mb']:.0f} MB  solver {res['solver']}  load {res['load_average']:.1f}",
              flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
