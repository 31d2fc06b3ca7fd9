"""Independent checks of ``strips.json`` as written, and of the sheets a layout wrote from it.

Nothing here asks the build: no report, no ``StripSet``, no measure of :mod:`geometry.strips`.
The file is read with :mod:`json` and judged on its own coordinates, exactly as written (what the
layout reads and the laser cuts), with shapely for the polygons and numpy for the widths.

What the file holds per strip (``geometry/strips/export.py``, ``docs/CONTRACTS.md``): ``quads2d``
``(q, 4, 2)``, the flattened quads in order along the strip, corners ``0 -> 1`` along one side,
``3 -> 2`` along the other, so ``0-3`` is a quad's first rung and ``1-2`` its last (the next quad's
first); ``outline2d`` ``(p, 2)``, the cut outline; ``crossings`` (``with``, ``at3d``, ``at2d``,
``over``); ``closed`` (a loop: no ends, so no tips); ``joins`` (``label``, ``end``: a ``.J0`` label
is a loop's seam, where a piece of a loop cut elsewhere goes on, so no tip either).

Each function returns plain figures (floats, ints, strings, lists, dicts), so that a test can
assert on them and the sweep (``bench/sweep.py``) can tabulate them::

    doc = read_doc(job / "strips.json")
    figures = check_strips_doc(doc, min_width=3.0)
    assert not figures["problems"], figures["problems"][:5]
    sheets = check_sheets(job / "sheets")
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from shapely import STRtree
from shapely.geometry import LinearRing, Point, Polygon
from shapely.ops import unary_union
from shapely.validation import explain_validity

__all__ = ["read_doc", "rung_points", "rung_lengths", "across_widths", "outline_problem", "folded_quads", "quads_overlap_mm2",
           "outline_area_mismatch", "marks_off_strip_mm", "along_surface", "seam_ends", "crossing_problems", "narrowest_beyond_ends",
           "family_spread", "check_strips_doc", "check_strips_file", "check_sheets", "TIP_RUNGS"]

#: Rungs at each end of an open strip that may taper (the issue's contract: "beyond the last
#: three rungs at each end, no rung is narrower than the minimum width").
TIP_RUNGS = 3
#: A crossing's two marks (``at3d`` on each partner) may stand this far apart, as a share of the
#: narrower partner's median rung: each family's quads are their own piecewise-flat surface, up to
#: about a millimetre off the mesh on either side, so the two marks of one crossing differ by a
#: few millimetres on a curved part, mostly along the surface's normal, which is left out
#: (:func:`along_surface`); a mark a whole strip's width away along the surface points at another
#: crossing.
MARKS_APART_SHARE = 1.0
#: ... and never less than this, mm: a strip a fraction of a millimetre wide (no minimum width) has
#: its marks that close by the file's rounding and the quads' offsets alone, and a millimetre is
#: within what a weaver matches by eye.
MARKS_APART_FLOOR_MM = 1.0
#: A mark (``at2d``) may stand this far outside its strip's outline, mm (the file's rounding and
#: the outline's straight edges between rung ends).
MARK_OFF_STRIP_MM = 0.05


def read_doc(path) -> dict:
    """``strips.json`` as written (plain :func:`json.load`, nothing converted)."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


def _quads(strip):
    q = np.asarray(strip["quads2d"], float)
    if q.ndim != 3 or q.shape[1:] != (4, 2):
        raise ValueError(f"{strip.get('id')}: quads2d is not (q, 4, 2), got {q.shape}")
    return q


def rung_points(strip):
    """The ends of every rung across the strip, in order along it: ``(q + 1, 2, 2)``, ``[k, 0]`` on
    one side, ``[k, 1]`` on the other (the quads' ``0-3`` rungs, then the last quad's ``1-2``)."""
    q = _quads(strip)
    first = np.stack([q[:, 0], q[:, 3]], 1)
    last = np.stack([q[-1:, 1], q[-1:, 2]], 1)
    return np.concatenate([first, last])


def rung_lengths(strip):
    """Length of every rung (the chord across the strip), mm, ``(q + 1,)``."""
    R = rung_points(strip)
    return np.linalg.norm(R[:, 1] - R[:, 0], axis=1)


def _point_to_polyline(P, L):
    """Distance from each point of ``P (n, 2)`` to the polyline ``L (m, 2)``."""
    if len(L) == 1:
        return np.linalg.norm(P - L[0], axis=1)
    A, B = L[:-1], L[1:]
    d = B - A
    dd = np.maximum((d * d).sum(1), 1e-300)
    t = np.clip(((P[:, None, :] - A[None]) * d[None]).sum(-1) / dd[None], 0.0, 1.0)
    C = A[None] + t[..., None] * d[None]
    return np.linalg.norm(P[:, None, :] - C, axis=-1).min(1)


def across_widths(strip):
    """The width across the strip at every rung, mm, ``(q + 1,)``: from each rung end the distance to
    the other side (the polyline of the other side's rung ends), the smaller of the two. Unlike a
    rung's length it does not count a rung's slant as width."""
    R = rung_points(strip)
    a, b = R[:, 0], R[:, 1]
    return np.minimum(_point_to_polyline(a, b), _point_to_polyline(b, a))


def outline_problem(strip):
    """None when ``outline2d`` is a simple valid polygon (shapely: the ring ``is_simple``, the
    polygon ``is_valid``, some area), else what is wrong (shapely's ``explain_validity``)."""
    P = np.asarray(strip["outline2d"], float)
    if P.ndim != 2 or P.shape[1] != 2 or len(P) < 3 or not np.isfinite(P).all():
        return "outline2d is not a list of at least 3 finite [x, y] points"
    ring = LinearRing(P)
    poly = Polygon(P)
    if not ring.is_simple:
        return f"outline2d is not simple ({explain_validity(poly)})"
    if not poly.is_valid:
        return f"outline2d is not a valid polygon ({explain_validity(poly)})"
    if poly.area <= 0:
        return "outline2d encloses no area"
    return None


def _quad_polygons(strip):
    out = []
    for k, quad in enumerate(_quads(strip)):
        # a tip's quad has two equal corners: a triangle
        keep = [0] + [i for i in range(1, 4) if np.linalg.norm(quad[i] - quad[i - 1]) > 1e-9]
        pts = quad[keep]
        if len(pts) > 1 and np.linalg.norm(pts[-1] - pts[0]) <= 1e-9:
            pts = pts[:-1]
        out.append((k, Polygon(pts) if len(pts) >= 3 else Polygon()))
    return out


def folded_quads(strip):
    """Indices of the flattened quads that are not simple polygons (a bow-tie: the strip folds
    over itself inside one quad)."""
    return [k for k, p in _quad_polygons(strip) if not p.is_empty and not p.is_valid]


def quads_overlap_mm2(strip):
    """How much of the flattened strip lies on itself, mm^2: the area shared by any two of its
    (simple) quads (neighbours along the strip share a rung and nothing more, unless the strip
    folds back there). 0 for a strip that lies flat without overlap; see :func:`folded_quads` for
    a quad folded on itself."""
    good, index = [], []
    for k, p in _quad_polygons(strip):
        if not p.is_empty and p.is_valid and p.area > 0:
            good.append(p)
            index.append(k)
    if len(good) < 2:
        return 0.0
    tree = STRtree(good)
    left, right = tree.query(good, predicate="intersects")
    overlap = 0.0
    for i, j in zip(left, right):
        if i < j:
            overlap += float(good[i].intersection(good[j]).area)
    return overlap


def outline_area_mismatch(strip):
    """``|area(outline) - area(union of quads)| / area(union of quads)``: whether the outline cut is
    the flattened strip its quads make (0 when it is its boundary exactly)."""
    quads = [p for _, p in _quad_polygons(strip) if p.is_valid and p.area > 0]
    if not quads:
        return float("inf")
    union = unary_union(quads)
    outline = Polygon(np.asarray(strip["outline2d"], float))
    if not outline.is_valid:
        outline = outline.buffer(0)
    return float(outline.symmetric_difference(union).area / union.area)


def marks_off_strip_mm(strip):
    """How far the furthest crossing mark (``at2d``) of the strip lies outside its outline, mm (0
    when every mark is on the strip; inf when the outline is unusable and there are marks)."""
    marks = strip.get("crossings", [])
    if not marks:
        return 0.0
    outline = Polygon(np.asarray(strip["outline2d"], float))
    if not outline.is_valid:
        outline = outline.buffer(0)
    if outline.is_empty:
        return float("inf")
    return float(max(outline.distance(Point(c["at2d"])) for c in marks))


def _quad_frames(strip):
    """Centres and unit normals of a strip's 3D quads, ``(q, 3)`` each (a tip's triangle too)."""
    q = np.asarray(strip["quads3d"], float).reshape(-1, 4, 3)
    n = np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 1])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return q.mean(axis=1), np.where(length > 0, n / np.maximum(length, 1e-300), 0.0)


def along_surface(strip, at3d, offset):
    """The part of each ``offset (n, 3)`` that lies along the strip (in the plane of its 3D quad
    nearest to ``at3d (n, 3)``), mm: what moves a mark across or along the strip, its part along
    the surface's normal left out."""
    centres, normals = _quad_frames(strip)
    k = np.linalg.norm(np.asarray(at3d, float)[:, None] - centres[None], axis=-1).argmin(1)
    n = normals[k]
    off = np.asarray(offset, float)
    return np.linalg.norm(off - (off * n).sum(1, keepdims=True) * n, axis=1)


def crossing_problems(strips, marks_apart_share: float = MARKS_APART_SHARE):
    """Every crossing a strip names must stand on its partner: the partner exists, names this
    strip back as often as it is named, one over and one under, no partner mark the nearest of
    two of this strip's (a crossing on one strip only), and the two marks (``at3d``)
    apart along the surface (:func:`along_surface`: the two families' quads are two
    piecewise-flat surfaces, each up to the sag off the mesh, so their marks differ along the
    normal by that much and mean nothing by it) by at most ``marks_apart_share`` of the
    narrower partner's median rung length, and at least :data:`MARKS_APART_FLOOR_MM`.

    Returns
    -------
    problems : list of str
        One line per fault: ``"<id>: crossing with <partner> ..."``.
    figures : dict
        ``crossings`` (marks counted on both strips), ``marks_apart_max_mm`` (in 3D),
        ``marks_apart_along_max_mm`` (along the surface) and ``marks_apart_max_share`` (that,
        of the narrower partner's median rung).
    """
    by_id = {s["id"]: s for s in strips}
    median = {s["id"]: float(np.median(rung_lengths(s))) for s in strips}
    share_max = along_max = apart_max = 0.0
    problems = []
    seen = 0
    for s in strips:
        sid = s["id"]
        named = {}
        for c in s.get("crossings", []):
            named.setdefault(c["with"], []).append(c)
        for pid, mine in named.items():
            partner = by_id.get(pid)
            if partner is None:
                problems.append(f"{sid}: crossing with {pid}, which is not in the file")
                continue
            theirs = [d for d in partner.get("crossings", []) if d["with"] == sid]
            if len(theirs) != len(mine):
                problems.append(f"{sid}: {len(mine)} crossings with {pid}, {pid} has {len(theirs)} with {sid}")
                continue
            A = np.asarray([c["at3d"] for c in mine], float).reshape(-1, 3)
            B = np.asarray([d["at3d"] for d in theirs], float).reshape(-1, 3)
            D = np.linalg.norm(A[:, None] - B[None], axis=-1)
            nearest = D.argmin(1)
            along = along_surface(s, A, B[nearest] - A)
            width = max(min(median[sid], median[pid]), 1e-9)
            twice = sorted({int(j) for j in nearest if (nearest == j).sum() > 1})
            if twice:  # two of this strip's marks point at one of the partner's: one crossing is on one strip only
                problems.append(f"{sid}: {len(twice)} of {pid}'s marks are the nearest of two of {sid}'s "
                                f"(first at {np.round(B[twice[0]], 2).tolist()})")
            for i, j in enumerate(nearest):
                seen += 1
                apart_max = max(apart_max, float(D[i, j]))
                along_max = max(along_max, float(along[i]))
                share_max = max(share_max, float(along[i]) / width)
                if along[i] > max(marks_apart_share * width, MARKS_APART_FLOOR_MM):
                    problems.append(f"{sid}: crossing with {pid} at {np.round(A[i], 2).tolist()} is "
                                    f"{along[i]:.2f} mm along the surface from {pid}'s nearest mark "
                                    f"({along[i] / width:.2f} of the narrower strip's median rung)")
                elif bool(mine[i]["over"]) == bool(theirs[j]["over"]):
                    problems.append(f"{sid}: crossing with {pid} is {'over' if mine[i]['over'] else 'under'} "
                                    f"on both strips")
    return problems, {"crossings": seen, "marks_apart_max_mm": apart_max, "marks_apart_along_max_mm": along_max,
                      "marks_apart_max_share": share_max}


def seam_ends(strip):
    """Which ends of a strip are no ends, ``(start, end)`` bool: both for a closed loop; for a piece
    of a loop cut elsewhere (at a fold or a pinch), the end carrying the loop's seam (a join whose
    label ends in ``.J0``: there the strip goes on into its other piece, so it may not taper)."""
    if strip.get("closed"):
        return True, True
    ends = {j.get("end") for j in strip.get("joins", []) if str(j.get("label", "")).endswith(".J0")}
    return "start" in ends, "end" in ends


def _beyond_ends(strip, widths, skip: int):
    start, end = seam_ends(strip)
    return widths[(0 if start else skip):len(widths) - (0 if end else skip)]


def narrowest_beyond_ends(strip, skip: int = TIP_RUNGS, measure=rung_lengths):
    """The narrowest rung beyond the last ``skip`` rungs at each end that is not a seam
    (:func:`seam_ends`; all rungs of a closed strip), mm, with its index along the strip;
    ``(None, None)`` for a strip too short to have any."""
    w = measure(strip)
    inner = _beyond_ends(strip, w, skip)
    if not len(inner):
        return None, None
    k = int(np.argmin(inner))
    return float(inner[k]), k + (0 if seam_ends(strip)[0] else skip)


def family_spread(strips, skip: int = TIP_RUNGS, measure=rung_lengths):
    """Per family: ``p5``, ``p95``, ``spread`` (p95 / p5) and ``rungs`` of the rungs beyond the
    ends (:func:`narrowest_beyond_ends`)."""
    out = {}
    for fam in sorted({s["family"] for s in strips}):
        r = [_beyond_ends(s, measure(s), skip) for s in strips if s["family"] == fam]
        r = np.concatenate(r) if r else np.zeros(0)
        if not len(r):
            continue
        p5, p95 = np.percentile(r, [5, 95])
        out[fam] = {"p5": float(p5), "p95": float(p95), "spread": float(p95 / p5) if p5 > 0 else float("inf"),
                    "rungs": int(len(r))}
    return out


def check_strips_doc(doc, min_width: float | None = None, skip: int = TIP_RUNGS,
                     marks_apart_share: float = MARKS_APART_SHARE) -> dict:
    """Every check of one ``strips.json`` document.

    Parameters
    ----------
    doc : dict
        What :func:`read_doc` returns.
    min_width : float, optional
        The minimum width asked for, mm (None or 0: no width check, the figures still come).
    skip : int
        Rungs at each end of an open strip that may taper.

    Returns
    -------
    figures : dict
        ``strips`` (count), ``problems`` (list of str, each naming the strip, the check and the
        figure: empty when the file passes), ``bad_outlines`` (ids), ``overlapping`` (ids),
        ``narrowest_mm`` / ``narrowest_strip`` (the narrowest rung beyond the ends, by rung
        length), ``narrowest_across_mm`` (the same by :func:`across_widths`), ``under_min``
        (``[(id, narrowest mm), ...]`` of the strips with a rung under ``min_width`` beyond the
        ends), ``rungs_under_min`` / ``rungs_beyond_ends`` (counts), ``spread`` (per family, see
        :func:`family_spread`), ``crossings``, ``marks_apart_max_mm``, ``outline_mismatch_max``
        (:func:`outline_area_mismatch`), ``marks_off_strip_max_mm``.
    """
    strips = doc["strips"]
    problems = []
    bad, overlapping, under = [], [], []
    narrowest, narrowest_id, narrowest_across = float("inf"), None, float("inf")
    rungs_under = rungs_total = 0
    mismatch_max = off_max = 0.0
    floor = min_width * (1 - 1e-9) if min_width else None
    for s in strips:
        sid = s["id"]
        why = outline_problem(s)
        if why:
            bad.append(sid)
            problems.append(f"{sid}: {why}")
        folds = folded_quads(s)
        if folds:
            overlapping.append(sid)
            problems.append(f"{sid}: {len(folds)} flattened quad(s) fold over themselves (quad {folds[0]} of "
                            f"{len(s['quads2d'])})")
        ov = quads_overlap_mm2(s)
        if ov > 1e-3:
            if sid not in overlapping:
                overlapping.append(sid)
            problems.append(f"{sid}: the flattened strip overlaps itself by {ov:.3f} mm2")
        if not why:
            mm = outline_area_mismatch(s)
            mismatch_max = max(mismatch_max, mm)
            if mm > 1e-3:
                problems.append(f"{sid}: outline2d differs from its quads by {mm:.2%} of the strip's area")
        off = marks_off_strip_mm(s)
        off_max = max(off_max, off)
        if off > MARK_OFF_STRIP_MM:
            problems.append(f"{sid}: a crossing mark lies {off:.2f} mm off the strip")
        w = rung_lengths(s)
        inner = _beyond_ends(s, w, skip)
        rungs_total += len(inner)
        if len(inner):
            k = int(np.argmin(inner))
            if inner[k] < narrowest:
                narrowest, narrowest_id = float(inner[k]), sid
            narrowest_across = min(narrowest_across, float(_beyond_ends(s, across_widths(s), skip).min()))
            if floor is not None:
                n_under = int((inner < floor).sum())
                if n_under:
                    rungs_under += n_under
                    at = k + (0 if seam_ends(s)[0] else skip)
                    under.append((sid, float(inner[k])))
                    problems.append(f"{sid}: {n_under} rung(s) under {min_width:g} mm beyond the "
                                    f"{skip} at each end, narrowest {inner[k]:.2f} mm (rung {at} of {len(w)})")
    cross, cfig = crossing_problems(strips, marks_apart_share)
    problems += cross
    return {"strips": len(strips), "problems": problems, "bad_outlines": bad, "overlapping": overlapping,
            "narrowest_mm": None if narrowest_id is None else narrowest, "narrowest_strip": narrowest_id,
            "narrowest_across_mm": None if narrowest_id is None else narrowest_across,
            "under_min": sorted(under, key=lambda x: x[1]), "rungs_under_min": rungs_under,
            "rungs_beyond_ends": rungs_total, "spread": family_spread(strips, skip),
            "outline_mismatch_max": mismatch_max, "marks_off_strip_max_mm": off_max, **cfig}


def check_strips_file(path, min_width: float | None = None, skip: int = TIP_RUNGS) -> dict:
    """:func:`check_strips_doc` of the file at ``path``."""
    return check_strips_doc(read_doc(path), min_width, skip)


def check_sheets(folder, strip_ids=None) -> dict:
    """The sheets a layout wrote into ``folder``: every file ``layout.json`` names exists and is not
    empty, the sheet files on disk are those it names, ``sheets.pdf`` is there, and (with
    ``strip_ids``) every strip is placed.

    Returns
    -------
    figures : dict
        ``sheets`` (count of ``sheet_NN.svg`` on disk), ``files`` (checked), ``problems`` (list of str).
    """
    folder = Path(folder)
    problems = []
    summary = folder / "layout.json"
    if not summary.is_file() or summary.stat().st_size == 0:
        return {"sheets": 0, "files": 0, "problems": [f"{summary}: missing or empty"]}
    doc = json.loads(summary.read_text(encoding="utf-8"))
    named = set()
    placed = set()
    for sheet in doc.get("sheets", []):
        for name in sheet.get("files", {}).values():
            named.add(name)
        for part in sheet.get("parts", []):
            placed.add(part.get("strip", part.get("id")))
    pdf = doc.get("pdf", {}).get("file", "sheets.pdf")
    named.add(pdf)
    for name in sorted(named):
        f = folder / name
        if not f.is_file():
            problems.append(f"{name}: named by layout.json, not written")
        elif f.stat().st_size == 0:
            problems.append(f"{name}: empty")
    on_disk = {f.name for f in folder.glob("sheet_*.*")}
    for name in sorted(on_disk - named):
        problems.append(f"{name}: on disk, not in layout.json")
    svgs = sorted(folder.glob("sheet_*.svg"))
    if not svgs:
        problems.append("no sheet was written")
    if strip_ids is not None:
        missing = sorted(set(strip_ids) - placed)
        if missing:
            problems.append(f"{len(missing)} strips on no sheet: {', '.join(missing[:6])}")
    return {"sheets": len(svgs), "files": len(named), "problems": problems}
