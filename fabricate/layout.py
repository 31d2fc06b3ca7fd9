"""The layout stage: ``strips.json`` in, a folder of sheets out.

Writes, for each sheet ``NN`` (01, 02, ...): ``sheet_NN.svg``, ``sheet_NN.dxf``, ``sheet_NN.png``
and ``sheet_NN.gcode``; for all sheets ``sheets.pdf`` (paper, tiled true scale) and
``layout.json`` (where every strip went, utilisation, time estimates). Every file is written
atomically; files of an earlier layout with more sheets are removed at the end.
"""
from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path

import numpy as np

from geometry.errors import InputError
from geometry.files import atomic_write_json, atomic_write_text
from geometry.strips.contract import outline_fault

from .artwork import strip_artwork, transform_art
from .gcode import sheet_gcode
from .gcode_check import check_gcode
from .materials import get_material
from .nesting import check_nesting, nest_best, split_strips
from .planner import Machine
from .sheet_dxf import write_sheet_dxf
from .sheet_pdf import write_sheets_pdf
from .sheet_png import write_sheet_png
from .sheet_svg import write_sheet_svg
from .pocket_nesting import nest_pockets
from .sparrow_nesting import nest_sparrow

_TRY_BOTH_ORDERS = 60     # up to this many parts both placing orders are tried
_POCKET_BUDGET_S = 8.0    # the pocket nesting tries no further placing order after this long
_SHEET_FILE = re.compile(r"^sheet_(\d{2,})\.(svg|dxf|png|gcode)$")


def read_strips(path) -> list:
    """Read and validate ``strips.json``; returns the list of strip dicts.

    Raises
    ------
    InputError
        Missing or unreadable file, not JSON, no ``strips`` list, a strip without a usable
        ``outline2d``, duplicate ids, malformed crossings.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("strips.json not found", path=path,
                         hint="run `rig foliate MESH --out DIR --strips N` first") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read strips.json: {exc}", path=path) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})",
                         path=path, hint="re-run `rig foliate` to write it again") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("strips"), list):
        raise InputError('expected an object with a "strips" list', path=path)
    strips = doc["strips"]
    if not strips:
        raise InputError("strips.json holds no strips", path=path)
    seen = set()
    out = []
    for k, s in enumerate(strips):
        where = f"strip {k}" + (f" ({s.get('id')})" if isinstance(s, dict) and "id" in s else "")
        if not isinstance(s, dict):
            raise InputError(f"{where} is not an object", path=path)
        sid = s.get("id")
        if not isinstance(sid, str) or not sid:
            raise InputError(f'{where} has no "id" string', path=path)
        if sid in seen:
            raise InputError(f"strip id {sid!r} appears twice", path=path)
        seen.add(sid)
        outline = s.get("outline2d")
        try:
            P = np.asarray(outline, float)
        except (TypeError, ValueError):
            P = np.zeros((0,))
        if P.ndim != 2 or P.shape[1] != 2 or len(P) < 3 or not np.isfinite(P).all():
            raise InputError(f'{where}: "outline2d" must be a list of at least 3 [x, y] points in mm',
                             path=path, hint="strips.json must come from a Leafweave foliate run "
                             "that writes outlines (see docs/CONTRACTS.md)")
        area = 0.5 * float(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))
        # The strips' own contract for an outline (geometry.strips.contract): a file can come
        # from elsewhere, so what is read is checked as the foliate stage checks what it writes.
        why = outline_fault(P)
        if why == "the outline encloses no area":
            raise InputError(f'{where}: "outline2d" encloses no area', path=path)
        if why:
            raise InputError(f'{where}: "outline2d" {why.removeprefix("the outline ")}', path=path,
                             hint="the strip's flattening overlaps itself: re-run `rig foliate`, which cuts such "
                                  "a strip into pieces before it writes strips.json")
        crossings = s.get("crossings", [])
        if not isinstance(crossings, list):
            raise InputError(f'{where}: "crossings" must be a list', path=path)
        for c in crossings:
            at = c.get("at2d") if isinstance(c, dict) else None
            try:
                ok = at is not None and np.asarray(at, float).shape == (2,) and np.isfinite(at).all()
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise InputError(f'{where}: every crossing needs "at2d": [x, y]', path=path)
        joins = s.get("joins", [])
        if not isinstance(joins, list):
            raise InputError(f'{where}: "joins" must be a list of labels', path=path)
        strip = dict(s)
        strip["label"] = str(s.get("label", sid))
        strip["outline2d"] = P.tolist() if area > 0 else P[::-1].tolist()
        out.append(strip)
    return out


def parse_sheet(sheet) -> tuple:
    """A sheet size from ``(w, h)`` or text ``"600x400"`` (mm); raises InputError if malformed."""
    if isinstance(sheet, str):
        m = re.fullmatch(r"\s*(\d+(?:\.\d*)?)\s*[xX*]\s*(\d+(?:\.\d*)?)\s*(?:mm)?\s*", sheet)
        if not m:
            raise InputError(f"sheet size {sheet!r} is not WIDTHxHEIGHT in millimetres",
                             hint="for example --sheet 600x400")
        return float(m.group(1)), float(m.group(2))
    try:
        w, h = (float(v) for v in sheet)
    except (TypeError, ValueError):
        raise InputError(f"sheet size {sheet!r} is not (width, height) in millimetres") from None
    return w, h


def _progress(progress, f, msg):
    if progress:
        progress(float(min(1.0, max(0.0, f))), msg)


def layout_job(strips_json, out_dir, *, sheet=(600.0, 400.0), margin=5.0, spacing=3.0,
               material="card", paper="a4", job_name=None, progress=None, materials_file=None,
               rotation_step_deg=None, machine: Machine | None = None, nest="fast",
               nest_seconds=60.0) -> dict:
    """Lay the strips of ``strips_json`` out on sheets and write every output.

    Parameters
    ----------
    strips_json : path
        ``DIR/strips.json``.
    out_dir : path
        Folder for the sheets (created).
    sheet : (2,) float
        Sheet (bed) size, mm.
    margin, spacing : float
        Distance from the sheet edge, and between parts, mm.
    material : str
        Material preset name (see :mod:`fabricate.materials`).
    paper : {"a4", "letter"}
        Paper of ``sheets.pdf``.
    job_name : str, optional
        Defaults to the name of the strips folder.
    progress : callable, optional
    materials_file : path, optional
        The user's own materials (added to the presets).
    rotation_step_deg : float, optional
        Restrict rotations to multiples of this step.
    machine : Machine, optional
        Motion settings for the time estimate; its bed defaults to ``sheet``.
    nest : {"fast", "thorough"}
        "fast": the station's own nesting, seconds. "thorough": that, then sparrow's search
        (:mod:`fabricate.sparrow_nesting`), first for one sheet fewer, then for a shorter band
        on the last sheet; the better nesting is kept.
    nest_seconds : float
        sparrow's time for each of its (at most two) runs with ``nest="thorough"``.

    Returns
    -------
    dict
        The summary also written to ``layout.json``.
    """
    t0 = time.perf_counter()
    timings = {}
    if nest not in ("fast", "thorough"):
        raise InputError(f"unknown nesting {nest!r}", hint="use fast or thorough")
    if not (nest_seconds > 0 and math.isfinite(nest_seconds)):
        raise InputError(f"the nesting time must be a positive number of seconds, not {nest_seconds}")
    strips_json = Path(strips_json)
    out_dir = Path(out_dir)
    W, H = parse_sheet(sheet)
    paper = paper or "a4"
    if not (W > 0 and H > 0 and math.isfinite(W) and math.isfinite(H)):
        raise InputError(f"sheet size must be positive, not {W:g} x {H:g} mm")
    if not 0 <= margin < min(W, H) / 2 or spacing < 0:
        raise InputError(f"margin {margin:g} mm and spacing {spacing:g} mm do not suit a "
                         f"{W:g} x {H:g} mm sheet")
    mat = get_material(material, materials_file)
    if margin < mat.kerf_mm / 2:
        raise InputError(f"margin {margin:g} mm is less than half the kerf of {mat.name}",
                         hint="use a margin of at least a millimetre")
    if machine is None:
        machine = Machine(bed=(W, H))
    elif machine.bed[0] < W - 1e-9 or machine.bed[1] < H - 1e-9:
        raise InputError(f"the sheet {W:g} x {H:g} mm is larger than the bed "
                         f"{machine.bed[0]:g} x {machine.bed[1]:g} mm")
    # the job's name: the folder holding strips.json, or the one above a stage folder
    folder = strips_json.resolve().parent
    if folder.name in ("foliate", "strips") and folder.parent.name:
        folder = folder.parent
    job = job_name or folder.name or "leafweave"

    t = time.perf_counter()
    strips = read_strips(strips_json)
    _progress(progress, 0.02, f"read {len(strips)} strips")
    pieces = split_strips(strips, sheet=(W, H), margin=margin, rotation_step_deg=rotation_step_deg)
    arts = [strip_artwork(p) for p in pieces]
    timings["prepare"] = time.perf_counter() - t
    _progress(progress, 0.1, f"{len(pieces)} pieces, artwork ready")

    t = time.perf_counter()
    outlines = [a.outline for a in arts]
    # Two placing orders (the file's, which keeps neighbouring strips together, and largest first)
    # when there are few enough parts for the second run to be cheap; the better nesting is kept.
    few = len(outlines) <= _TRY_BOTH_ORDERS
    orders = ("given", "area") if few else ("area",)
    # of the progress bar, 0.1 to 0.6 is nesting: sparrow's search takes most of it when asked for
    end = 0.2 if nest == "thorough" else 0.6
    share = (end - 0.1) / 2 if few else end - 0.1   # the rest goes to the pocket nesting
    nesting = nest_best(outlines, orders=orders, sheet=(W, H), margin=margin, spacing=spacing,
                        rotation_step_deg=rotation_step_deg,
                        progress=(lambda f, m: _progress(progress, 0.1 + share * f, m)))
    method = "raster"
    if few:
        # stacking neighbours row on row, with the pockets under hooks and crescents filled,
        # suits long curved strips; the better nesting is kept
        pockets = nest_pockets(outlines, sheet=(W, H), margin=margin, spacing=spacing,
                               rotation_step_deg=rotation_step_deg, time_budget_s=_POCKET_BUDGET_S,
                               progress=(lambda f, m: _progress(progress, 0.1 + share * (1 + f), m)))
        if _nesting_key(pockets) < _nesting_key(nesting):
            nesting, method = pockets, "pockets"
    problems = check_nesting(outlines, nesting)
    if problems:  # a bug, not a user's mistake: never write a layout that fails its own check
        raise AssertionError("nesting failed its exact check: " + "; ".join(problems[:5]))
    timings["nest"] = time.perf_counter() - t
    tried = {method: _nesting_figures(nesting)}
    if nest == "thorough":
        t = time.perf_counter()
        fast_sheets = nesting.sheet_count
        # first for one sheet fewer, then for the same count with a shorter band on the last one
        try:
            thorough = nest_sparrow(outlines, sheet=(W, H), margin=margin, spacing=spacing,
                                    rotation_step_deg=rotation_step_deg,
                                    pockets=max(0, fast_sheets - 2), max_runs=min(2, fast_sheets),
                                    seconds=nest_seconds,
                                    progress=(lambda f, m: _progress(progress, end + (0.6 - end) * f, m)))
        except (ValueError, RuntimeError) as exc:
            # sparrow refusing a shape or failing its search costs the search, never the layout
            thorough, failure = None, f"sparrow failed: {exc}"
        else:
            failure = f"no layout on {fast_sheets} sheets or fewer"
        problems = check_nesting(outlines, thorough) if thorough is not None else []
        if thorough is None:
            tried["sparrow"] = failure
        elif problems:
            # never kept, but recorded: it would be a fault of the adapter or of sparrow
            tried["sparrow"] = "failed the exact check: " + "; ".join(problems[:3])
        else:
            tried["sparrow"] = _nesting_figures(thorough)
            if _nesting_key(thorough) < _nesting_key(nesting):
                nesting, method = thorough, "sparrow"
        timings["nest_thorough"] = time.perf_counter() - t

    out_dir.mkdir(parents=True, exist_ok=True)
    util = nesting.utilisation()
    sheets_out = []
    placed_by_sheet = []
    t_files = time.perf_counter()
    gcode_s = 0.0
    for s in range(nesting.sheet_count):
        nn = f"{s + 1:02d}"
        placements = nesting.on_sheet(s)
        placed = [transform_art(arts[p.index], p.matrix()) for p in placements]
        placed_by_sheet.append(placed)
        title = f"{job} sheet {s + 1} of {nesting.sheet_count}"
        write_sheet_svg(out_dir / f"sheet_{nn}.svg", placed, (W, H), title=title)
        write_sheet_dxf(out_dir / f"sheet_{nn}.dxf", placed, (W, H), title=title)
        write_sheet_png(out_dir / f"sheet_{nn}.png", placed, (W, H), margin=margin)
        tg = time.perf_counter()
        text, gsum = sheet_gcode(placed, mat, machine=machine, job_name=job, sheet_index=s,
                                 sheet_count=nesting.sheet_count)
        check = check_gcode(text, bed=machine.bed)
        if not check.ok:
            raise AssertionError("generated G-code fails its check: " + "; ".join(check.messages(5)))
        atomic_write_text(out_dir / f"sheet_{nn}.gcode", text)
        gcode_s += time.perf_counter() - tg
        sheets_out.append({
            "sheet": s + 1,
            "files": {k: f"sheet_{nn}.{k}" for k in ("svg", "dxf", "png", "gcode")},
            "utilisation": round(util["per_sheet"][s], 4),
            "part_area_mm2": round(nesting.part_area[s], 1),
            "estimated_s": gsum["estimated_s"],
            "gcode": gsum,
            "parts": [{"id": pieces[p.index]["id"], "label": pieces[p.index]["label"],
                       "strip": pieces[p.index].get("piece_of", pieces[p.index]["id"]),
                       "angle_deg": round(p.angle_deg, 4),
                       "offset_mm": [round(p.offset[0], 4), round(p.offset[1], 4)]}
                      for p in placements],
        })
        _progress(progress, 0.6 + 0.35 * (s + 1) / nesting.sheet_count,
                  f"wrote sheet {s + 1} of {nesting.sheet_count}")
    timings["gcode"] = gcode_s
    t = time.perf_counter()
    plan = write_sheets_pdf(out_dir / "sheets.pdf", placed_by_sheet, (W, H), paper=paper, title=job)
    timings["pdf"] = time.perf_counter() - t
    timings["files"] = time.perf_counter() - t_files

    # every strip exactly once: itself, or all of its pieces
    placed_ids = [pieces[p.index]["id"] for p in nesting.placements]
    strip_ids = {s["id"] for s in strips}
    covered = {pieces[p.index].get("piece_of", pieces[p.index]["id"]) for p in nesting.placements}
    if covered != strip_ids or len(placed_ids) != len(set(placed_ids)):
        raise AssertionError("layout lost or duplicated a strip")

    _remove_stale(out_dir, nesting.sheet_count)
    skipped = {a.key: a.skipped for a in arts if a.skipped}
    summary = {
        "job": job,
        "strips_json": str(strips_json),
        "sheet_mm": [W, H], "margin_mm": margin, "spacing_mm": spacing,
        "rotation_step_deg": rotation_step_deg,
        "material": mat.to_dict(),
        "strips": len(strips), "pieces": len(pieces),
        "split": sorted({p["piece_of"] for p in pieces if "piece_of" in p}),
        "sheet_count": nesting.sheet_count,
        "nesting": method,
        "nestings_tried": tried,
        "utilisation": round(util["overall"], 4),
        "utilisation_full_sheets": round(util["full_sheets"], 4),
        "utilisation_note": "overall = strip area / (all sheets but the last + the used band of the "
                            "last, up to its highest strip plus the margin)",
        "estimated_s": round(sum(s["estimated_s"] for s in sheets_out), 1),
        "machine": {"max_rate_mm_min": list(machine.max_rate),
                    "acceleration_mm_s2": list(machine.acceleration),
                    "junction_deviation_mm": machine.junction_deviation,
                    "planner_blocks": machine.blocks, "bed_mm": list(machine.bed)},
        "pdf": {"file": "sheets.pdf", **{k: v for k, v in plan.items()}},
        "legend": {"cut": "red: outline, cut through (kerf compensated in the G-code)",
                   "score": "blue: crossing mark; solid = this strip goes over the partner, "
                            "broken = under",
                   "engrave": "black: partner label beside each mark, the strip's label, "
                              "join labels at cut ends (matching ends carry the same label)"},
        "labels_skipped": skipped,
        "sheets": sheets_out,
    }
    timings["total"] = time.perf_counter() - t0
    summary["timings_s"] = {k: round(v, 3) for k, v in timings.items()}
    atomic_write_json(out_dir / "layout.json", summary)
    _progress(progress, 1.0, f"{nesting.sheet_count} sheets, utilisation {util['overall']:.0%}")
    return summary


def _nesting_figures(nesting) -> dict:
    """Sheet count and utilisation of a nesting, for the summary's record of what was tried."""
    return {"sheets": nesting.sheet_count,
            "utilisation": round(nesting.utilisation()["overall"], 4)}


def _nesting_key(nesting) -> tuple:
    """Fewest sheets first, then the highest utilisation (as nest_best ranks its runs)."""
    return (nesting.sheet_count, -round(nesting.utilisation()["overall"], 6))


def _remove_stale(out_dir: Path, count: int):
    """Remove sheet files of an earlier layout that had more sheets than this one."""
    for f in out_dir.iterdir():
        m = _SHEET_FILE.match(f.name)
        if m and int(m.group(1)) > count:
            f.unlink()
