"""The strips tests' own measure of ``strips.json`` as written: nothing here comes from the code under
test (shapely for the outlines, numpy on the file's quads for the widths)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon

TIPS = 3  # rungs at each end that may taper


def read(path) -> dict:
    return json.loads(Path(path).read_text())


def bad_outlines(doc) -> list:
    """Ids of the strips whose written outline is no simple polygon with area."""
    bad = []
    for s in doc["strips"]:
        poly = Polygon(np.asarray(s["outline2d"], float))
        if not (poly.is_valid and poly.exterior.is_simple and poly.area > 0):
            bad.append(s["id"])
    return bad


def rungs(s):
    """A written strip's rung lengths, both end rungs included."""
    q = np.asarray(s["quads2d"], float)
    return np.concatenate([np.linalg.norm(q[:, 3] - q[:, 0], axis=1), np.linalg.norm(q[-1:, 2] - q[-1:, 1], axis=1)])


def rungs_beyond_tips(s):
    """The rungs beyond the last :data:`TIPS` at each end; a closed loop's seam (its ``.J0`` join)
    is no end."""
    r = rungs(s)
    seam = {j["end"] for j in s.get("joins", []) if j["label"].endswith(".J0")}
    keep = np.ones(len(r), bool)
    if "start" not in seam:
        keep[:TIPS] = False
    if "end" not in seam:
        keep[len(r) - TIPS:] = False
    return r[keep]


def width_figures(doc, min_width):
    """``(narrow, total, narrowest, spread)``: rungs beyond the tips under ``min_width``, all rungs,
    the narrowest beyond the tips, and per family p95 / p5 of the rungs beyond the tips."""
    narrow, total, narrowest, fam = 0, 0, np.inf, {"h": [], "v": []}
    for s in doc["strips"]:
        b = rungs_beyond_tips(s)
        total += len(rungs(s))
        narrow += int((b < min_width * (1 - 1e-9)).sum())
        if len(b):
            narrowest = min(narrowest, float(b.min()))
            fam[s["family"]].append(b)
    spread = {}
    for f, parts in fam.items():
        if parts:
            p5, p95 = np.percentile(np.concatenate(parts), [5, 95])
            spread[f] = float(p95 / p5)
    return narrow, total, narrowest, spread


def unpaired_crossings(doc, atol=None) -> list:
    """Crossings not on both partners: for every pair of strips, each holds as many marks naming
    the other, each mark's nearest partner mark (in 3D) is within ``atol`` mm, on the other side,
    and no partner mark is the nearest of two. The two marks stand on the two strips over one
    surface point, each up to its quads' distance from the surface apart: ``atol`` defaults to 3%
    of the quads' bounding-box diagonal (twice the 1.5% the quads' distance is held to)."""
    by_id = {s["id"]: s for s in doc["strips"]}
    if atol is None:
        P = np.concatenate([np.asarray(s["quads3d"], float).reshape(-1, 3) for s in doc["strips"]])
        atol = 0.03 * float(np.linalg.norm(np.ptp(P, axis=0)))
    bad = []
    for s in doc["strips"]:
        partners = {c["with"] for c in s["crossings"]}
        for other_id in partners:
            mine = [c for c in s["crossings"] if c["with"] == other_id]
            other = by_id.get(other_id)
            theirs = [] if other is None else [d for d in other["crossings"] if d["with"] == s["id"]]
            if len(mine) != len(theirs):
                bad.append((s["id"], other_id))
                continue
            P = np.asarray([d["at3d"] for d in theirs], float)
            used = set()
            for c in mine:
                dist = np.linalg.norm(P - np.asarray(c["at3d"], float), axis=1)
                k = int(np.argmin(dist))
                if dist[k] > atol or k in used or theirs[k]["over"] == c["over"]:
                    bad.append((s["id"], other_id))
                used.add(k)
    return bad
