"""Benchmark of the strips stage: Sophie (21k vertices, with its corners), an 80k-vertex torus, the
Kitten (genus 1, a body on a thin handle: cut lines placed by measured sag) and the genus-2 Eight.

Run by hand::

    .venv/bin/python bench/strips.py [--strips 40] [--repeat 3] [--out DIR]
    .venv/bin/python bench/strips.py --bound --strips 24   # what 24 h strips on the Kitten can reach

For each mesh: the conformal map (for reference), then ``build_strips`` (cut lines, crossings,
quads, regrouping, unfolding, weave, measurements) on the model scaled to 200 mm with the paper's
minimum width (``--min-width``, 3 mm as the console's default; 0 for none) and the given number
of strips per family, best of
``--repeat`` runs, per stage; then the whole ``write_strips`` stage (files and picture included).
Target: ``build_strips`` under 2 s beyond the conformal map.

With ``--levers``: the levers on even widths (issue 15) on the Kitten, the Bimba (closed genus 0)
and a dumbbell (genus 0 with a thin neck, built in code), at 24 strips per family and 200 mm: the
cut-line placement (``equalize``) and the quasi-conformal option (15 degrees), each without the
minimum width, with the minimum width (3 mm) alone, and with it and the regrouping for even widths
(``even_widths``, the default: spread target 3), each with its rung
widths (p5, spread p95/p5 per family), the share of inner rungs under 3 mm, coverage, distance,
marks, floats and time::

    .venv/bin/python bench/strips.py --levers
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
from geometry.strips import build_strips, rung_sag_bound  # noqa: E402
from geometry.strips.widths import SPREAD_TARGET  # noqa: E402
from rig.strips_stage import scaled_to_size, write_strips  # noqa: E402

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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strips", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--min-width", type=float, default=3.0,
                    help="the paper's minimum width, as the console's and the station's default (0: none)")
    ap.add_argument("--out", type=Path, default=None, help="keep the written files here")
    ap.add_argument("--bound", action="store_true",
                    help="only the Kitten's rung bound for --strips h strips "
                         "(geometry.strips.bounds.rung_sag_bound)")
    ap.add_argument("--levers", action="store_true",
                    help="each lever's width figures on the Kitten, the Bimba and a dumbbell (issue 15)")
    args = ap.parse_args(argv)
    if args.levers:
        return levers(args.repeat)
    if args.bound:
        index = json.loads((MESHES / "index.json").read_text())
        V, F = read_mesh(MESHES / index["kitten"]["file"])
        out = rung_sag_bound(conformal_map(V, F), args.strips, family="h")
        print(json.dumps({"kitten": out}))
        return out
    results = {}
    for name, V, F, corners in _meshes():
        t = time.perf_counter()
        cmap = conformal_map(V, F, corners=corners)
        t_conf = time.perf_counter() - t
        best, rep = None, None
        cmap200, _ = scaled_to_size(cmap, 200.0)  # millimetres, as the stage has them
        for _ in range(args.repeat):
            t = time.perf_counter()
            ss = build_strips(cmap200, args.strips, args.strips, min_width=args.min_width or None)
            dt = time.perf_counter() - t
            if best is None or dt < best:
                best, rep = dt, ss.report
        diag = rep["distance_to_mesh_mm"]["max"] / max(rep["distance_to_mesh_mm"]["max_rel_diagonal"], 1e-300)
        out = args.out / name if args.out else Path(tempfile.mkdtemp(prefix=f"strips-{name}-"))
        t = time.perf_counter()
        summary = write_strips(cmap, out, strips=args.strips, strips_v=args.strips, size=200.0,
                               min_width=args.min_width or None)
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


def _lever_meshes():
    index = json.loads((MESHES / "index.json").read_text())
    for name in ("kitten", "bimba"):
        yield name, *read_mesh(MESHES / index[name]["file"])
    from tests.geometry.meshes import dumbbell
    yield "dumbbell", *dumbbell(subdivisions=5)


def levers(repeat=1, min_width=3.0):
    """Each lever's figures (see the module docstring), best time of ``repeat`` runs."""
    from geometry.strips.widths import width_figures
    results = {}
    for name, V, F in _lever_meshes():
        t = time.perf_counter()
        cmap, _ = scaled_to_size(conformal_map(V, F), 200.0)
        t_conf = time.perf_counter() - t
        for eq, qc in (("sag", 0.0), ("mean", 0.0), ("max", 0.0), (False, 0.0), ("sag", 15.0)):  # 0: conformal
            # The paper's minimum alone, then with the regrouping for even widths (the default).
            for mw, even in ((None, None), (min_width, None), (min_width, SPREAD_TARGET)):
                best, ss = None, None
                for _ in range(repeat):
                    t = time.perf_counter()
                    s = build_strips(cmap, 24, 24, equalize=eq, min_width=mw, quasi_conformal=qc, even_widths=even)
                    dt = time.perf_counter() - t
                    if best is None or dt < best:
                        best, ss = dt, s
                rep = ss.report
                fig = width_figures(ss.strips, min_width)
                key = f"{name} equalize={eq} min_width={mw} even_widths={even} quasi_conformal={qc}"
                results[key] = {
                    "conformal_s": round(t_conf, 3), "build_strips_s": round(best, 3),
                    **{f"p5_{f}_mm": round(fig[f]["p5"], 3) for f in fig},
                    **{f"spread_{f}": round(fig[f]["spread"], 2) for f in fig},
                    "under_min_width": round(sum(fig[f]["narrow"] for f in fig) / sum(fig[f]["rungs"] for f in fig), 4),
                    "coverage": {k: round(v, 3) for k, v in rep["coverage"].items()},
                    "distance_rel_max": round(rep["distance_to_mesh_mm"]["max_rel_diagonal"], 4),
                    "marks_apart_mm": round(rep["marks_apart_mm"]["max"], 3),
                    "floats": rep["weave"]["conflicts"],
                    "junctions": {f: rep["min_width"][f]["junctions"] for f in "hv"} if "min_width" in rep else None,
                    "lines": {f: rep[f] for f in "hv"},
                    "notes": rep.get("placement_notes", []),
                }
                print(json.dumps({key: results[key]}), flush=True)
    return results


if __name__ == "__main__":
    main()
