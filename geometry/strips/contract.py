"""The contract every strip meets before ``strips.json`` is written, checked in one place.

A strip (piece) as it will be written (its coordinates rounded to
:data:`geometry.strips.flatten_report.WRITTEN_DECIMALS`, as :func:`geometry.strips.export.strips_json`
rounds them) keeps the contract when:

- **outline**: its ``outline2d`` is a simple polygon (shapely: valid, and its ring simple), with
  area;
- **no overlap**: the flattened strip does not lie on itself: every triangle of every quad (split
  along its fold diagonal) turns counter-clockwise. With a simple outline that is enough: the
  outline winds once around every point inside it, and that winding number is the number of
  (counter-clockwise) triangles covering the point, so none is covered twice;
- **crossings**: every crossing mark stands on both partners: the partner strip holds the same
  cell, names this strip, and lies on the other side (over against under);
- **width**: beyond the last :data:`TIP_RUNGS` rungs at each end (a tip may taper; a closed
  loop's seam is no end), no rung is narrower than the minimum width (a tail or a pinch may not
  be);
- **sides**: every quad side as written within :data:`~geometry.strips.flatten_report.SIDE_TOLERANCE`
  (0.1%) of its 3D side as written.

The distance of the quads to the surface and how far apart the two marks of a crossing land are
figures of the whole set (the report's ``distance_to_mesh_mm`` and ``marks_apart_mm``):
:func:`set_figures` says whether they meet :data:`DISTANCE_TARGET_REL` and :data:`MARKS_TARGET_MM`.

Everything is vectorised per strip (numpy for the widths, sides and triangles; one shapely polygon
per strip): on 100 strips of a few hundred quads the check takes milliseconds.
"""
from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Polygon

from .flatten_report import SIDE_TOLERANCE, WRITTEN_DECIMALS

__all__ = ["TIP_RUNGS", "DISTANCE_TARGET_REL", "MARKS_TARGET_MM", "outline_fault", "folded_quads", "overlap_fault",
           "rung_widths", "seam_ends", "narrow_rungs", "strip_faults", "crossing_faults", "contract_faults", "set_figures"]

# Rungs at each end of an open strip that may be narrower than the minimum width: its tip.
TIP_RUNGS = 3

# The quads' greatest distance to the surface, as a share of the bounding-box diagonal, and the
# greatest distance of a crossing's two marks carried back to the mesh (the weavable-strips issue).
DISTANCE_TARGET_REL = 0.015
MARKS_TARGET_MM = 1.0


def written(x):
    """Coordinates as ``strips.json`` holds them."""
    return np.round(np.asarray(x, float), WRITTEN_DECIMALS)


def outline_fault(outline):
    """Why an outline ``(k, 2)`` is no simple polygon with area, or None.

    The polygon is taken as written (no rounding here: pass what the file holds)."""
    P = np.asarray(outline, float)
    if P.ndim != 2 or P.shape[1] != 2 or len(P) < 3 or not np.isfinite(P).all():
        return "the outline is not a list of at least 3 finite [x, y] points"
    area = 0.5 * float(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))
    scale = float(np.ptp(P, axis=0).max())
    if not abs(area) > 1e-9 * max(scale, 1e-300) ** 2:
        return "the outline encloses no area"
    poly = Polygon(P)
    if not poly.is_valid:
        return f"the outline crosses itself ({shapely.is_valid_reason(poly)})"
    if not poly.exterior.is_simple:
        return "the outline touches itself"
    return None


def _signed_areas(T):
    """Twice the signed area of triangles ``(..., 3, 2)``."""
    a, b, c = T[..., 0, :], T[..., 1, :], T[..., 2, :]
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])


def folded_quads(quads2d, diag02):
    """The quads ``(n, 4, 2)`` (as written) one of whose triangles, split along the fold diagonal
    (``diag02 : (n,) bool``), turns clockwise, ``(n,) bool``."""
    Q = written(quads2d)
    d02 = np.asarray(diag02, bool)
    first = np.where(d02[:, None, None], Q[:, [0, 1, 2]], Q[:, [0, 1, 3]])
    second = np.where(d02[:, None, None], Q[:, [0, 2, 3]], Q[:, [1, 2, 3]])
    A = np.stack([_signed_areas(first), _signed_areas(second)], axis=1)
    # A sliver (a tip's triangle, two corners in one point) has no area: rounding each coordinate
    # to 10^-decimals mm may turn it by up to about that times its longest side (twice the area).
    side = np.stack([np.linalg.norm(T[:, [1, 2, 0]] - T, axis=-1).max(axis=-1) for T in (first, second)], axis=1)
    return (A < -4 * 10.0 ** -WRITTEN_DECIMALS * side).any(axis=1)


def overlap_fault(quads2d, diag02):
    """Where a flattened strip (whose outline is simple) lies on itself: its first triangle that
    turns clockwise, or None. ``quads2d : (n, 4, 2)``, ``diag02 : (n,) bool`` the fold diagonal."""
    Q = written(quads2d)
    bad = np.flatnonzero(folded_quads(Q, diag02))
    return None if not len(bad) else f"quad {int(bad[0])} of {len(Q)} lies folded over ({len(bad)} such)"


def rung_widths(quads2d):
    """A strip's flattened rung lengths, both end rungs included, ``(n + 1,)``."""
    q = np.asarray(quads2d, float)
    return np.concatenate([np.linalg.norm(q[:, 3] - q[:, 0], axis=1), np.linalg.norm(q[-1:, 2] - q[-1:, 1], axis=1)])


def seam_ends(joins):
    """Which ends of a strip are the seam of a closed loop (its ``J0`` join), ``(start, end)``:
    there the strip goes on, so its rungs there are no tip."""
    ends = {j.get("end") for j in joins if isinstance(j, dict) and str(j.get("label", "")).endswith(".J0")}
    return "start" in ends, "end" in ends


def narrow_rungs(quads2d, seams, min_width: float):
    """The rungs narrower than ``min_width`` that count, ``(n + 1,) bool``: all but the last
    :data:`TIP_RUNGS` at each end that is not a seam (``seams``: (start, end) bool; a closed loop
    in one piece has both)."""
    r = rung_widths(quads2d)
    narrow = r < min_width * (1 - 1e-9)
    if not seams[0]:
        narrow[:TIP_RUNGS] = False
    if not seams[1]:
        narrow[len(r) - TIP_RUNGS:] = False
    return narrow


def _side_error(Q3, Q2):
    Q3, Q2 = written(Q3), written(Q2)
    pairs = ((0, 1), (1, 2), (2, 3), (3, 0))
    l3 = np.stack([np.linalg.norm(Q3[:, j] - Q3[:, i], axis=1) for i, j in pairs], axis=1)
    l2 = np.stack([np.linalg.norm(Q2[:, j] - Q2[:, i], axis=1) for i, j in pairs], axis=1)
    real = l3 > 1e-3  # mm: a tip's coinciding corners are no side
    return float((np.abs(l2 - l3)[real] / l3[real]).max()) if real.any() else 0.0


def strip_faults(strip, min_width: float | None = None) -> list[tuple[str, str]]:
    """The clauses of the contract one strip breaks, ``[(kind, what), ...]``; kinds ``"outline"``,
    ``"overlap"``, ``"width"``, ``"sides"``. Crossings are a matter of pairs: :func:`crossing_faults`."""
    faults = []
    why = outline_fault(written(strip.outline2d))
    if why:
        faults.append(("outline", why))
    else:
        d02 = strip.diag02 if strip.diag02 is not None else np.ones(len(strip.quads2d), bool)
        why = overlap_fault(strip.quads2d, d02)
        if why:
            faults.append(("overlap", why))
    if min_width:
        narrow = narrow_rungs(written(strip.quads2d), seam_ends(strip.joins), min_width)
        if narrow.any():
            r = rung_widths(written(strip.quads2d))
            faults.append(("width", f"{int(narrow.sum())} of {len(r)} rungs narrower than {min_width:g} mm beyond "
                                    f"the tips, {float(r[narrow].min()):.2f} mm at the narrowest"))
    err = _side_error(strip.quads3d, strip.quads2d)
    if err > SIDE_TOLERANCE:
        faults.append(("sides", f"a side as cut is {100 * err:.3f}% off its quad (at most {100 * SIDE_TOLERANCE:g}%)"))
    return faults


def crossing_faults(strips) -> dict:
    """Crossing marks that do not stand on both partners, ``{strip id: [what, ...]}``: the partner
    must exist, hold the same cell once, name this strip, and lie on the other side."""
    marks = {}
    for s in strips:
        for c in s.crossings:
            marks.setdefault((s.id, int(c["cell"])), []).append(c)
    faults = {}
    for s in strips:
        for c in s.crossings:
            back = marks.get((c["with"], int(c["cell"])), [])
            if len(back) != 1 or back[0]["with"] != s.id or bool(back[0]["over"]) == bool(c["over"]):
                faults.setdefault(s.id, []).append(f"its crossing with {c['with']} (cell {c['cell']}) is not on "
                                                   f"{c['with']} as its partner's")
    return faults


def contract_faults(strips, min_width: float | None = None) -> dict:
    """Every clause broken, ``{strip id: [(kind, what), ...]}`` (empty: all strips keep the contract)."""
    out = {}
    for s in strips:
        f = strip_faults(s, min_width)
        if f:
            out[s.id] = f
    for sid, what in crossing_faults(strips).items():
        out.setdefault(sid, []).extend(("crossing", w) for w in what)
    return out


def set_figures(report) -> dict:
    """Whether the set's distance to the surface and its marks meet their targets."""
    dist = float(report["distance_to_mesh_mm"]["max_rel_diagonal"])
    marks = float(report.get("marks_apart_mm", {}).get("max", 0.0))
    return {"distance_max_rel_diagonal": round(dist, 5), "distance_within": bool(dist <= DISTANCE_TARGET_REL),
            "marks_apart_max_mm": round(marks, 4), "marks_within": bool(marks <= MARKS_TARGET_MM)}
