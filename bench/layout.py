"""Benchmark of the layout stage: 100 woven strips onto 600 x 400 mm sheets, and the Sophie strips.

Run by hand::

    .venv/bin/python bench/layout.py [--strips 100] [--repeat 2] [--sophie DIR] [--out DIR]

The synthetic set mixes arcs of annuli and wavy bands, 10-30 mm wide and 100-700 mm long (strips
longer than the sheet are split), with crossings every strip width. Reported per run: the whole
``layout_job`` (split, artwork, nesting, SVG/DXF/PNG/G-code per sheet, PDF) and its parts, the
sheet count and utilisation. ``--sophie DIR`` also lays out ``DIR/strips.json`` (for example from
``rig foliate sophie_quad.ply --corners 6,91,149,16676 --strips 24 --size 400 --out DIR``).
Target: 100 strips in under 10 s. Jobs of up to 60 pieces (Sophie's 49) also run the pocket
nesting, which tries several placing orders, so they take longer than the 100 synthetic strips.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fabricate.layout import layout_job  # noqa: E402
from tests.fabricate.strip_fixtures import strips_document, woven_set  # noqa: E402


def _run(strips_json, out, repeat):
    best = None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        summary = layout_job(strips_json, out, sheet=(600.0, 400.0), margin=5.0, spacing=3.0)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        if best is None or wall < best[0]:
            best = (wall, cpu, summary)
    wall, cpu, s = best
    # CPU time of this process: on a shared machine it says more than the wall clock
    return {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2), "timings_s": s["timings_s"],
            "strips": s["strips"],
            "pieces": s["pieces"], "sheets": s["sheet_count"], "nesting": s.get("nesting"),
            "utilisation": s["utilisation"],
            "utilisation_full_sheets": s["utilisation_full_sheets"],
            "per_sheet": [x["utilisation"] for x in s["sheets"]],
            "estimated_laser_s": s["estimated_s"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strips", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--sophie", type=Path, help="a folder with the Sophie strips.json")
    ap.add_argument("--out", type=Path, help="keep the sheets here")
    args = ap.parse_args(argv)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = args.out or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        src = work / "synthetic" / "strips.json"
        src.parent.mkdir(parents=True, exist_ok=True)
        strips = woven_set(args.strips, rng=np.random.default_rng(args.seed))
        src.write_text(json.dumps(strips_document(strips)))
        results[f"synthetic_{args.strips}"] = _run(src, src.parent / "sheets", args.repeat)
        if args.sophie:
            results["sophie"] = _run(args.sophie / "strips.json", work / "sophie_sheets", args.repeat)
    for name, r in results.items():
        # the 10 s target is the issue's, for the 100 synthetic strips; up to 60 pieces the layout
        # also runs the pocket nesting (several placing orders), so the Sophie run takes longer
        verdict = ""
        if name.startswith("synthetic"):
            ok = "under" if r["wall_s"] < 10.0 else "OVER"
            verdict = f" ({ok} the 10 s target in wall time)"
        print(f"{name}: {r['strips']} strips ({r['pieces']} pieces) -> {r['sheets']} sheets "
              f"({r['nesting']} nesting), "
              f"utilisation {r['utilisation']:.1%} (full sheets {r['utilisation_full_sheets']:.1%}), "
              f"{r['wall_s']:.2f} s wall, {r['cpu_s']:.2f} s CPU{verdict}")
        print("   ", json.dumps(r["timings_s"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
