"""Benchmark of the strips stage: Sophie (21k vertices, with its corners), an 80k-vertex torus, the
Kitten (genus 1, a body on a thin handle: cut lines placed by measured sag) and the genus-2 Eight.

Run by hand::

    .venv/bin/python bench/strips.py [--strips 40] [--repeat 3] [--out DIR]
    .venv/bin/python bench/strips.py --bound --strips 24   # what 24 h strips on the Kitten can reach

For each mesh: the conformal map (for reference), then ``build_strips`` (cut lines, crossings,
quads, unfolding, weave, measurements) with the given number of strips per family, best of
``--repeat`` runs, per stage; then the whole ``write_strips`` stage (files and picture included).
Target: ``build_strips`` under 2 s beyond the conformal map.
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from geometry.conformal import conformal_map  # noqa: E402
from geometry.mesh_io import read_mesh  # noqa: E402
from geometry.strip_set import build_strips  # noqa: E402
from rig.strips_stage import write_strips  # noqa: E402

MESHES = ROOT / ".." / "shared" / "data" / "meshes"


def _meshes():
    index = json.loads((MESHES / "index.json").read_text())
    V, F = read_mesh(MESHES / index["sophie_quad"]["file"])
    yield "sophie_quad", V, F, index["sophie_quad"]["corners"]
    from tests.geometry.meshes import torus
    V, F = torus(3.0, 1.0, n_vertices=80_000)
    yield "torus_80k", V, F, None
    V, F = read_mesh(MESHES / index["kitten"]["file"])  # genus 1: the measured placement
    yield "kitten", V, F, None
    V, F = read_mesh(MESHES / index["eight"]["file"])  # genus 2: traced leaves, forks at the zeros
    yield "eight", V, F, None


def rung_bound(cmap, n, tol=0.01, ns=256, nt=768, starts=12):
    """What no placement of ``n`` h cut lines on a torus can beat (about two minutes on the Kitten).

    Every h strip is spanned by flat rungs from one of its leaves to the other. On a grid of
    ``ns`` x ``nt`` surface points, the distance to the mesh of the points at 1/4, 1/2 and 3/4 of
    the rung between grid levels ``a`` and ``a + L`` (all ``ns`` places along the leaves) is that
    strip's rung sag; it grows with ``L``, so a greedy cover (each strip as wide as the sag
    allows) from the best of ``starts`` starts needs the fewest strips. Returns that count for
    ``tol`` (fraction of the diagonal) and, by bisection, the smallest sag ``n`` strips can keep.
    """
    import numpy as np
    from geometry import quad_chains as qc
    from geometry import strips as sp
    V, F = np.asarray(cmap.V, float), np.asarray(cmap.F, np.int64)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    frame = sp.strip_frame(cmap)
    if not (frame.periodic_s and frame.periodic_t):
        raise SystemExit("rung_bound: the mesh must map to a torus")
    g = qc.locate_crossings(V, F, sp.st_coordinates(cmap, frame), frame, np.arange(ns) / ns, np.arange(nt) / nt)
    P = g.points[g.pid]
    surface = qc.MeshDistance(V, F)
    frac = np.array([0.25, 0.5, 0.75])[None, :, None]
    cache = {}

    def sag(a, L):
        key = (a % nt, L)
        if key not in cache:
            A, B = P[:, a % nt], P[:, (a + L) % nt]
            cache[key] = float(surface((A[:, None] + frac * (B - A)[:, None]).reshape(-1, 3)).max())
        return cache[key]

    def count(sig, cap):
        best = cap + 1
        for x0 in range(0, nt, nt // starts):
            pos, k = x0, 0
            while pos < x0 + nt and k <= cap:
                L = 1
                while L < nt and sag(pos, L + 1) <= sig:
                    L += 1
                pos, k = pos + L, k + 1
            best = min(best, k)
        return best

    needed = count(tol * diag, 10 * n)
    lo, hi = 0.0, 0.05
    for _ in range(10):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if count(mid * diag, n) <= n else (mid, hi)
    return {"h_strips_needed": needed, "tolerance_rel_diagonal": tol,
            f"best_rung_sag_rel_diagonal_at_{n}": round(hi, 5)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strips", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None, help="keep the written files here")
    ap.add_argument("--bound", action="store_true",
                    help="only the Kitten's rung bound for --strips h strips (see rung_bound)")
    args = ap.parse_args(argv)
    if args.bound:
        index = json.loads((MESHES / "index.json").read_text())
        V, F = read_mesh(MESHES / index["kitten"]["file"])
        out = rung_bound(conformal_map(V, F), args.strips)
        print(json.dumps({"kitten": out}))
        return out
    results = {}
    for name, V, F, corners in _meshes():
        t = time.perf_counter()
        cmap = conformal_map(V, F, corners=corners)
        t_conf = time.perf_counter() - t
        best, rep = None, None
        for _ in range(args.repeat):
            t = time.perf_counter()
            ss = build_strips(cmap, args.strips, args.strips)
            dt = time.perf_counter() - t
            if best is None or dt < best:
                best, rep = dt, ss.report
        diag = rep["distance_to_mesh_mm"]["max"] / max(rep["distance_to_mesh_mm"]["max_rel_diagonal"], 1e-300)
        out = args.out / name if args.out else Path(tempfile.mkdtemp(prefix=f"strips-{name}-"))
        t = time.perf_counter()
        summary = write_strips(cmap, out, strips=args.strips, strips_v=args.strips, size=200.0)
        t_stage = time.perf_counter() - t
        results[name] = {
            "vertices": int(len(V)), "faces": int(len(F)), "case": cmap.case,
            "conformal_s": round(t_conf, 3), "build_strips_s": round(best, 3),
            "build_strips_stages_s": rep["timings_s"], "write_strips_s": round(t_stage, 3),
            "write_strips_stages_s": summary["timings_s"],
            "quads": rep["quads"], "crossings": rep["crossings"],
            "strips": {"h": rep["h"], "v": rep["v"]},
            "distance_to_mesh_rel_max": round(rep["distance_to_mesh_mm"]["max_rel_diagonal"], 5),
            "distance_rel_by_family": {
                f: {k: round(v / diag, 5) for k, v in d.items() if k in ("p99", "max")}
                for f, d in rep["distance_by_family_mm"].items()},
            "coverage": {k: round(v, 4) for k, v in rep["coverage"].items()},
            "out": str(out),
        }
        print(json.dumps({name: results[name]}, indent=1), flush=True)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"peak_rss_mb": round(peak_mb, 1)}))
    return results


if __name__ == "__main__":
    main()
