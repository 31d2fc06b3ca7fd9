"""Sweep of shapes x strip parameters through the foliate and layout stages (issue 23).

Every shape we have (the sample objects, every mesh of ``../shared/data/meshes``, the real plaque's
scan, the analytic cases of the tests) at strip counts 8 to 48 (the same count in both families,
as the station asks), sizes 100 to 300 mm and minimum widths 0 and 3 mm, each through what the
station runs: the foliate stage's strips (:func:`rig.strips_stage.write_strips`, on the conformal
map made once per shape as :func:`rig.foliating.foliate` makes it) and the layout stage
(:func:`fabricate.layout.layout_job` with the station's sheet, margin, spacing and material).

Each combination must end in valid sheets, judged on the files written by
``tests/geometry/strip_file_checks.py`` (its own measures, never the build's report), or be refused
with an :class:`geometry.errors.InputError` from the foliate stage (its message is recorded). It
prints a table: shape x parameters -> verdict, sheets, repairs (the strips report's ``repairs``,
when it has one), narrowest rung beyond the last three at each end, spread (p95/p5 per family),
seconds; and the total time.

Run by hand (outputs go to a temp folder, never the repository)::

    nice .venv/bin/python bench/sweep.py --quick                       # a few minutes
    nice .venv/bin/python bench/sweep.py --shapes sample --out rows.json
    nice .venv/bin/python bench/sweep.py --jobs 2 --out rows.json --failures fails.md   # the full grid

Time (measured on this 2-core machine, shared, with ``--jobs 2``): strips alone about 10 s a
combination (1 to 45 s: the scanned ring and 48 strips the slowest), layout as much again; 240
combinations of 20 shapes in 19.4 min with ``--no-layout``. The whole grid (27 shapes x 48) is
some 2 hours strips alone, 4 with layout: run it by shape (``--shapes``) or overnight.

``--station`` runs :func:`rig.foliating.foliate` whole for each combination (the conformal map
again every time, as a job does) instead of reusing the map.

Verdicts: ``sheets`` (valid strips and sheets; ``strips`` with ``--no-layout``: valid strips), ``refused`` (InputError from the foliate stage:
the message), ``FAIL`` (the strips file or the sheets fail a check, or layout refused the file:
the first problems), ``ERROR`` (any other exception: a bug).
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from geometry.errors import InputError  # noqa: E402

SHARED = ROOT / ".." / "shared" / "data"
MESHES = SHARED / "meshes"
PLAQUE = SHARED / "captures" / "slmaster_plaque"

COUNTS = (8, 12, 16, 24, 32, 48)
SIZES = (100.0, 150.0, 200.0, 300.0)
MIN_WIDTHS = (0.0, 3.0)
# Issue 23: "the spread must be at most 3 at 24 strips and up" (with a minimum width: the evening
# of widths works through it)
SPREAD_MAX = 3.0
SPREAD_FROM = 24
QUICK = {"shapes": ("sample:ring", "sample:vase", "sample:dome", "analytic:torus", "analytic:flat_rectangle",
                    "analytic:flat_annulus"),
         "counts": (12, 24), "sizes": (150.0,), "min_widths": (3.0,)}


def _analytic():
    """The analytic cases of the tests (tests/geometry/meshes.py), as the strips tests build them."""
    from tests.geometry import meshes as m

    rng = np.random.default_rng
    return {
        "flat_rectangle": lambda: m.flat_rectangle(2.0, 1.0, n_vertices=1500)[:2],
        "bent_rectangle": lambda: m.bent_rectangle(2.0, 1.0, n_vertices=3000)[:2],
        "flat_annulus": lambda: m.flat_annulus(n_vertices=4000, rng=rng(0))[:2],
        "cone": lambda: m.cone(n_vertices=3000, rng=rng(0))[:2],
        "torus": lambda: m.torus(3.0, 1.0, n_vertices=6000)[:2],
        "square_ring": lambda: m.square_ring()[:2],
        "swept_frame": lambda: m.swept_frame()[:2],
        "holed_block": lambda: m.holed_block(h=0.05, nz=8)[:2],
        "holed_plate": lambda: m.holed_plate()[:2],
        "double_plate": lambda: m.double_plate()[:2],
        "icosphere": lambda: m.icosphere(4, jitter=0.1, rng=rng(2))[:2],
        "dumbbell": lambda: m.dumbbell()[:2],
    }


def _plaque_mesh(cache: Path):
    """The real plaque's mesh as the station makes it (``rig calibrate --import``, ``rig scan``,
    ``rig mesh``), built once into ``cache`` (about 20 s)."""
    mesh = cache / "plaque" / "job" / "mesh.ply"
    if not mesh.is_file():
        if not (PLAQUE / "caliInfo.yml").is_file():
            raise InputError("the plaque's capture is not there", path=PLAQUE)
        root = cache / "plaque"
        root.mkdir(parents=True, exist_ok=True)
        py = [sys.executable, "-m", "rig.cli"]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        for cmd in (["calibrate", "--import", str(PLAQUE / "caliInfo.yml"), "--projector-size", "1920x1024",
                     "--out", str(root / "calibration.json")],
                    ["scan", "--captures", str(PLAQUE / "images"), "--sequence", "slmaster", "--calibration",
                     str(root / "calibration.json"), "--views", "1", "--out", str(root / "job")],
                    ["mesh", str(root / "job")]):
            subprocess.run(py + cmd, check=True, env=env, cwd=root, stdout=subprocess.DEVNULL)
    return mesh


def _scanned_sample(name: str, cache: Path):
    """A sample object's mesh as a job makes it (``rig run --sim --no-cut`` up to the mesh stage,
    station defaults), built once into ``cache`` (about a minute)."""
    root = cache / f"scan_{name}"
    mesh = root / "jobs" / "job" / "mesh.ply"
    if not mesh.is_file():
        root.mkdir(parents=True, exist_ok=True)
        from geometry.mesh_io import write_ply
        from sim.samples import sample_object

        write_ply(root / f"{name}.ply", *sample_object(name))
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        # the whole job runs; only its mesh is kept (the sweep foliates it again at every parameter)
        subprocess.run([sys.executable, "-m", "rig.cli", "run", "--object", str(root / f"{name}.ply"), "--sim",
                        "--no-cut", "--jobs", str(root / "jobs"), "--name", "job"], env=env, cwd=root,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if not mesh.is_file():
            raise InputError(f"the simulated job of sample {name} made no mesh", path=root / "jobs" / "job")
    return mesh


def shape_names(cache: Path | None = None) -> list:
    """Every shape of the sweep, small first."""
    from sim.samples import SAMPLE_NAMES

    names = [f"sample:{n}" for n in SAMPLE_NAMES] + [f"scan:{n}" for n in SAMPLE_NAMES]
    names += [f"analytic:{n}" for n in _analytic()]
    if (MESHES / "index.json").is_file():
        index = json.loads((MESHES / "index.json").read_text())
        names += [f"shared:{n}" for n in sorted(index, key=lambda n: index[n]["vertices"])]
    if (PLAQUE / "caliInfo.yml").is_file():
        names.append("plaque")
    return names


def load_shape(name: str, cache: Path):
    """``(V, F, mesh_path or None)`` of a shape of :func:`shape_names`."""
    from geometry.mesh_io import read_mesh

    kind, _, rest = name.partition(":")
    if kind == "sample":
        from sim.samples import sample_object

        return (*sample_object(rest), None)
    if kind == "scan":
        path = _scanned_sample(rest, cache)
        return (*read_mesh(path), path)
    if kind == "analytic":
        V, F = _analytic()[rest]()
        return np.asarray(V, float), np.asarray(F, np.int64), None
    if kind == "shared":
        entry = json.loads((MESHES / "index.json").read_text())[rest]
        path = MESHES / entry["file"]
        return (*read_mesh(path), path)
    if name == "plaque":
        path = _plaque_mesh(cache)
        return (*read_mesh(path), path)
    raise InputError(f"unknown shape {name!r}", hint="see --list")


def station_map(V, F):
    """The conformal map :func:`rig.foliating.foliate` makes for strips as the station's foliate
    stage asks (largest component kept, the holes that would not regroup closed, no corners)."""
    from geometry.conformal import conformal_map
    from geometry.topology import connected_components, keep_largest_component
    from rig.foliating import _filled  # the stage's own choice of holes to close

    count, _ = connected_components(F)
    if count > 1:
        V, F, _ = keep_largest_component(V, F)
    V, F, _ = _filled(V, F)
    return conformal_map(V, F)


def _repairs(summary):
    rep = summary.get("repairs")
    if rep is None:
        return None
    if isinstance(rep, (list, tuple)):
        return len(rep)
    if isinstance(rep, dict):
        vals = [v for v in rep.values() if isinstance(v, (int, float)) and not isinstance(v, bool)]
        return int(sum(vals)) if vals else len(rep)
    return rep


def run_one(cmap, mesh_path, out: Path, count: int, size: float, min_width: float, station: bool = False,
            layout: bool = True) -> dict:
    """One combination: strips, the independent check of ``strips.json``, layout (unless not
    ``layout``), the check of the sheets. Returns the row."""
    from fabricate.layout import layout_job
    from geometry.files import atomic_write_json
    from rig.stages.layout import PARAMS

    LAYOUT = {p.name: p.default for p in PARAMS}  # the layout stage's declared defaults
    from tests.geometry.strip_file_checks import check_sheets, check_strips_file

    row = {"count": count, "size_mm": size, "min_width_mm": min_width}
    fol = out / "foliate"
    t0 = time.perf_counter()
    try:
        if station:
            from rig.foliating import foliate

            report = foliate(mesh_path, fol, strips=count, strips_v=count, size=size, min_width=min_width,
                             keep_largest=True)
            summary = report["strips"]
        else:
            from rig.strips_stage import write_strips

            summary = write_strips(cmap, fol, strips=count, strips_v=count, size=size, min_width=min_width)
            atomic_write_json(fol / "report.json", {"strips": summary})
    except InputError as exc:
        row.update(verdict="refused", message=exc.message, hint=exc.hint, seconds=time.perf_counter() - t0)
        return row
    except Exception as exc:  # noqa: BLE001 - a sweep records a bug and goes on
        row.update(verdict="ERROR", message=f"foliate: {type(exc).__name__}: {exc}",
                   trace=traceback.format_exc(limit=4), seconds=time.perf_counter() - t0)
        return row
    row["strips_s"] = time.perf_counter() - t0
    row["repairs"] = _repairs(summary)
    row["pieces"] = summary.get("pieces")
    problems = []
    try:
        figures = check_strips_file(fol / "strips.json", min_width)
    except Exception as exc:  # noqa: BLE001 - an unreadable file is a failure, not the sweep's end
        figures = {"problems": [f"strips.json unreadable: {type(exc).__name__}: {exc}"], "strips": 0}
    problems += figures["problems"]
    row["strips"] = figures.get("strips")
    row["narrowest_mm"] = figures.get("narrowest_mm")
    row["narrowest_strip"] = figures.get("narrowest_strip")
    row["narrowest_across_mm"] = figures.get("narrowest_across_mm")
    row["rungs_under_min"] = figures.get("rungs_under_min")
    row["rungs_beyond_ends"] = figures.get("rungs_beyond_ends")
    row["spread"] = {f: round(v["spread"], 3) for f, v in figures.get("spread", {}).items()}
    row["bad_outlines"] = figures.get("bad_outlines", [])
    row["marks_apart_max_mm"] = figures.get("marks_apart_max_mm")
    if count >= SPREAD_FROM and min_width:  # the issue's bound on even widths (the evening needs a minimum)
        for fam, sp in sorted(row["spread"].items()):
            if sp > SPREAD_MAX:
                problems.append(f"family {fam}: spread {sp:.2f} > {SPREAD_MAX:g} (p95/p5 of the rungs beyond the "
                                f"ends) at {count} strips")
    t1 = time.perf_counter()
    if not layout:
        row["seconds"] = time.perf_counter() - t0
        row["problems"] = problems
        row["verdict"] = "FAIL" if problems else "strips"
        return row
    try:
        lay = layout_job(fol / "strips.json", out / "sheets", sheet=LAYOUT["sheet"], margin=LAYOUT["margin"],
                         spacing=LAYOUT["spacing"], material=LAYOUT["material"], paper="a4", job_name="sweep",
                         nest=LAYOUT["nest"])
        sheets = check_sheets(out / "sheets", strip_ids=[s for s in _ids(fol / "strips.json")])
        problems += [f"sheets: {p}" for p in sheets["problems"]]
        row["sheets"] = sheets["sheets"]
        row["sheet_count_reported"] = lay["sheet_count"]
    except InputError as exc:
        problems.append(f"layout refused: {exc.message}")
        row["sheets"] = 0
    except Exception as exc:  # noqa: BLE001
        problems.append(f"layout: {type(exc).__name__}: {exc}")
        row["sheets"] = 0
        row["trace"] = traceback.format_exc(limit=4)
    row["layout_s"] = time.perf_counter() - t1
    row["seconds"] = time.perf_counter() - t0
    row["problems"] = problems
    row["verdict"] = "FAIL" if problems else "sheets"
    return row


def _ids(path):
    return [s["id"] for s in json.loads(Path(path).read_text())["strips"]]


def sweep_shape(name, counts, sizes, min_widths, work: Path, cache: Path, station=False, keep=False,
                layout=True) -> list:
    """Every combination on one shape; the conformal map once (unless ``station``)."""
    rows = []
    t = time.perf_counter()
    base = {"shape": name}
    try:
        V, F, mesh_path = load_shape(name, cache)
        base["vertices"] = int(len(V))
        if station and mesh_path is None:
            from geometry.mesh_io import write_ply

            mesh_path = work / f"{name.replace(':', '_')}.ply"
            mesh_path.parent.mkdir(parents=True, exist_ok=True)
            write_ply(mesh_path, V, F)
        cmap = None if station else station_map(V, F)
    except Exception as exc:  # noqa: BLE001 - an InputError is a refusal, anything else a bug
        refused = isinstance(exc, InputError)
        why = {"verdict": "refused", "message": f"map: {exc.message}", "hint": exc.hint} if refused else \
            {"verdict": "ERROR", "message": f"map: {type(exc).__name__}: {exc}"}
        rows = [{**base, "count": c, "size_mm": s, "min_width_mm": m, **why, "seconds": 0.0}
                for c in counts for s in sizes for m in min_widths]
        for row in rows:
            print(format_row(row), flush=True)
        return rows
    base["map_s"] = round(time.perf_counter() - t, 3)
    base["case"] = None if cmap is None else cmap.case
    for c in counts:
        for s in sizes:
            for m in min_widths:
                out = work / name.replace(":", "_") / f"n{c}_s{s:g}_m{m:g}"
                row = {**base, **run_one(cmap, mesh_path, out, c, float(s), float(m), station=station,
                                             layout=layout)}
                rows.append(row)
                print(format_row(row), flush=True)
                if not keep and row["verdict"] in ("sheets", "strips", "refused"):
                    shutil.rmtree(out, ignore_errors=True)  # keep the files of the failures only
    return rows


def _fmt(x, spec):
    return "-" if x is None else format(x, spec)


def format_row(row) -> str:
    spread = row.get("spread") or {}
    what = ""
    if row["verdict"] in ("refused", "ERROR"):
        what = row.get("message", "")
    elif row["verdict"] == "FAIL":
        what = problem_summary(row["problems"])
    return (f"{row['shape']:<24} {row['count']:>3} {row['size_mm']:>5g} {row['min_width_mm']:>3g}  "
            f"{row['verdict']:<7} {_fmt(row.get('sheets'), '>3')} {_fmt(row.get('repairs'), '>4')} "
            f"{_fmt(row.get('narrowest_mm'), '>7.2f')} {_fmt(spread.get('h'), '>5.2f')} {_fmt(spread.get('v'), '>5.2f')} "
            f"{row.get('seconds', 0):>6.1f}  {what[:220]}")


HEADER = (f"{'shape':<24} {'n':>3} {'size':>5} {'min':>3}  {'verdict':<7} {'sht':>3} {'rep':>4} "
          f"{'narrow':>7} {'spr_h':>5} {'spr_v':>5} {'sec':>6}  what")


def _kind(problem: str) -> str:
    for key, kind in (("outline2d is not", "outline not simple"), ("overlaps itself", "overlaps itself"),
                      ("fold over", "folded quad"), ("rung(s) under", "rung under min"),
                      ("mark lies", "mark off strip"), ("crossing", "crossing"), ("layout", "layout"),
                      ("sheets:", "sheets"), ("outline2d differs", "outline vs quads"), ("spread", "spread")):
        if key in problem:
            return kind
    return "other"


def problem_summary(problems) -> str:
    """The problems of one combination grouped by check: count, strips, worst figure."""
    groups = {}
    for p in problems:
        groups.setdefault(_kind(p), []).append(p)
    parts = []
    for kind, items in groups.items():
        if kind in ("layout", "spread"):  # each says it all
            parts += items if kind == "spread" else items[:1]
            continue
        ids = [p.split(":")[0] for p in items]
        if kind == "rung under min":
            worst = min(items, key=lambda p: float(p.split("narrowest ")[1].split(" mm")[0]))
            parts.append(f"{kind}: {len(items)} strips ({', '.join(ids[:5])}{' ...' if len(ids) > 5 else ''}), "
                         f"worst {worst.split(': ', 1)[0]} {worst.split('narrowest ')[1]}")
        elif kind == "overlaps itself":
            worst = max(items, key=lambda p: float(p.split(" by ")[1].split(" mm2")[0]))
            parts.append(f"{kind}: {len(items)} ({', '.join(ids[:5])}{' ...' if len(ids) > 5 else ''}), "
                         f"worst {worst.split(': ', 1)[0]} {worst.split(' by ')[1]}")
        else:
            parts.append(f"{kind}: {len(items)} ({', '.join(ids[:5])}{' ...' if len(ids) > 5 else ''})"
                         + (f" e.g. {items[0].split(': ', 1)[1][:90]}" if kind in ("crossing", "other", "sheets")
                            else ""))
    return "; ".join(parts)


def failure_lines(rows) -> list:
    """One line per combination that did not end in valid sheets: shape, count, size, minimum width,
    what failed (check, strips, figure)."""
    out = []
    for r in rows:
        if r["verdict"] in ("FAIL", "ERROR"):
            what = r.get("message") if r["verdict"] == "ERROR" else problem_summary(r["problems"])
            out.append(f"- {r['shape']} n={r['count']} size={r['size_mm']:g} min={r['min_width_mm']:g}: "
                       f"{r['verdict']}: {what}")
    return out


def summary_by_shape(rows) -> dict:
    out = {}
    for r in rows:
        d = out.setdefault(r["shape"], {"sheets": 0, "strips": 0, "refused": 0, "FAIL": 0, "ERROR": 0,
                                        "seconds": 0.0})
        d[r["verdict"]] += 1
        d["seconds"] += r.get("seconds", 0.0) + 0.0
    return out


def _worker(args):
    name, counts, sizes, min_widths, work, cache, station, keep, layout = args
    logging.basicConfig(level=logging.ERROR)  # the stage's warnings are in the rows' figures
    return sweep_shape(name, counts, sizes, min_widths, Path(work), Path(cache), station, keep, layout)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", nargs="*", default=None,
                    help="shape names or prefixes (sample, scan, analytic, shared, plaque, or e.g. shared:kitten); "
                         "default: all")
    ap.add_argument("--counts", type=int, nargs="*", default=None, help=f"strips per family (default {COUNTS})")
    ap.add_argument("--sizes", type=float, nargs="*", default=None, help=f"sizes in mm (default {SIZES})")
    ap.add_argument("--min-widths", type=float, nargs="*", default=None, help=f"minimum widths in mm (default {MIN_WIDTHS})")
    ap.add_argument("--quick", action="store_true", help="a few shapes at 12 and 24 strips, 150 mm, 3 mm")
    ap.add_argument("--station", action="store_true", help="run rig.foliating.foliate whole for every combination")
    ap.add_argument("--no-layout", action="store_true",
                    help="judge strips.json only (verdict 'strips' instead of 'sheets'): the strips' contract, fast")
    ap.add_argument("--jobs", type=int, default=1, help="processes, one shape each (at most 2)")
    ap.add_argument("--out", type=Path, default=None, help="write the rows as JSON here (rewritten as shapes finish)")
    ap.add_argument("--failures", type=Path, default=None, help="write one line per failing combination here")
    ap.add_argument("--work", type=Path, default=None, help="folder for the jobs' files (default: a temp folder)")
    ap.add_argument("--keep", action="store_true", help="keep the files of passing combinations too")
    ap.add_argument("--list", action="store_true", help="list the shapes and stop")
    args = ap.parse_args(argv)
    work = args.work or Path(tempfile.mkdtemp(prefix="leafweave-sweep-"))
    cache = work / "_meshes"
    names = shape_names()
    if args.list:
        print("\n".join(names))
        return 0
    q = QUICK if args.quick else {}
    wanted = args.shapes if args.shapes is not None else q.get("shapes")
    if wanted:  # in the order asked
        names = list(dict.fromkeys(n for w in wanted for n in names if n == w or n.split(":")[0] == w))
    counts = args.counts or q.get("counts", COUNTS)
    sizes = args.sizes or q.get("sizes", SIZES)
    min_widths = args.min_widths if args.min_widths is not None else q.get("min_widths", MIN_WIDTHS)
    jobs = max(1, min(2, args.jobs))
    print(f"# {len(names)} shapes x {len(counts)} counts x {len(sizes)} sizes x {len(min_widths)} minimum widths; "
          f"files in {work}", flush=True)
    print(HEADER, flush=True)
    t0 = time.perf_counter()
    rows = []

    def record(new):
        rows.extend(new)
        if args.out:
            args.out.write_text(json.dumps({"rows": rows, "seconds": time.perf_counter() - t0}, indent=1, default=str))
        if args.failures:
            args.failures.write_text("\n".join(failure_lines(rows)) + "\n")

    tasks = [(n, counts, sizes, min_widths, str(work), str(cache), args.station, args.keep,
              not args.no_layout) for n in names]
    if jobs == 1:
        for t in tasks:
            record(_worker(t))
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for new in pool.map(_worker, tasks):
                record(new)
    total = time.perf_counter() - t0
    print()
    ok = "strips" if args.no_layout else "sheets"
    print(f"{'shape':<24} {ok:>6} {'refused':>7} {'FAIL':>5} {'ERROR':>5} {'seconds':>8}")
    for shape, d in summary_by_shape(rows).items():
        print(f"{shape:<24} {d[ok]:>6} {d['refused']:>7} {d['FAIL']:>5} {d['ERROR']:>5} {d['seconds']:>8.1f}")
    n = {v: sum(r["verdict"] == v for r in rows) for v in (ok, "refused", "FAIL", "ERROR")}
    print(f"total: {len(rows)} combinations: {n[ok]} {ok}, {n['refused']} refused, {n['FAIL']} FAIL, "
          f"{n['ERROR']} ERROR in {total:.1f} s")
    if args.out:
        args.out.write_text(json.dumps({"rows": rows, "seconds": total}, indent=1, default=str))
    return 0 if n["FAIL"] == n["ERROR"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
