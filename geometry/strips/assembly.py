"""Strip chains made into strips: unfolded, split where they would overlap, woven, marked, measured.

A chain is the quads of one strip in order (from :mod:`geometry.strips.build` or
:mod:`geometry.strips.genus`); :func:`assemble` unfolds each (:mod:`geometry.strips.flatten`),
cuts it where its flattening would overlap itself, chooses over and under for every crossing
(:mod:`geometry.strips.weave`), places the crossing marks and measures the result for the report.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..mesh_distance import MeshDistance
from ..raycast import RayScene
from .crossings import Crossings
from .flatten import flatten_chain, flatten_error, split_overlapping, strip_outline
from .flatten_report import flattening_report
from .repair import unfit_quads, width_segments
from .frame import StripFrame
from .levels import face_areas
from .marks import candidate_quads, marks_apart, meeting_marks
from .quads import fold_diagonal, nonplanarity, quad_areas, quad_triangles
from .weave import crossing_marks, plain_weave
from .widths import width_figures

__all__ = ["Strip", "StripSet", "assemble"]


@dataclass
class Strip:
    """One strip (or one piece of a strip split where its flattening would overlap itself).

    Attributes
    ----------
    id : str
        ``"h3"``, or ``"h3a"``, ``"h3b"`` for the pieces of a split strip.
    family : str
        ``"h"`` or ``"v"``.
    index : int
        The strip's index in its family (shared by its pieces).
    cells : (c,) int
        Crossing cells in order along the strip (cell ``j * n_h + k``: v strip ``j``, h strip ``k``).
    quads3d : (n, 4, 3) float
        ``n >= c``: a crossing cell much longer than wide is cut into several quads along the strip.
    quads2d : (n, 4, 2) float
    closed : bool
        A closed-loop leaf, cut open at one rung to be flattened.
    joins : list of dict
        ``{"label", "end", "at2d", "across"}`` for each end that meets another end: ``end`` is
        ``"start"`` (the first rung) or ``"end"`` (the last), ``across`` the rung's two corners in the
        flattened strip, ``at2d`` its midpoint. The two ends that meet carry the same label:
        ``h3.J0`` for the seam of a closed loop, ``h3.J1``, ... where a strip was split.
    crossings : list of dict
    """

    id: str
    family: str
    index: int
    cells: np.ndarray
    quads3d: np.ndarray
    quads2d: np.ndarray
    closed: bool
    joins: list
    crossings: list = field(default_factory=list)
    quad_cell: np.ndarray = None  # (n,) the crossing cell of each quad
    diag02: np.ndarray = None  # (n,) bool: the quad folds along its diagonal 0-2 (else 1-3)

    @property
    def label(self) -> str:
        return self.id

    @property
    def outline2d(self) -> np.ndarray:
        return strip_outline(self.quads2d)


@dataclass
class StripSet:
    """Both strip families of a conformal map, with what was measured on them."""

    frame: StripFrame
    levels_s: np.ndarray
    levels_t: np.ndarray
    crossings: Crossings
    cells: np.ndarray  # (n_v, n_h, 4) point ids
    strips: list
    over_h: np.ndarray  # (n_v, n_h) bool: the h strip lies over the v strip
    report: dict
    V: np.ndarray
    F: np.ndarray
    st: np.ndarray
    centres: np.ndarray  # (n_v, n_h, 3): the surface point at the conformal centre of each cell

    @property
    def n_h(self) -> int:
        return int(self.report["h"])

    @property
    def n_v(self) -> int:
        return int(self.report["v"])


def assemble(V, F, raw, centre_pts, n_cells, say, timings, t1, ends=None, init=None, strain=None, min_width=None):
    """Unfold, split, weave, mark and measure strip chains.

    ``raw``: per chain ``(family, index, quads3d, quad -> cell, cells, centre quad per cell, first
    quad per cell, closed[, forced folds: (n,) int8, -1 free, 1 along 0-2, 0 along 1-3])``;
    ``centre_pts``: the mark point of every cell; ``ends``: optional
    callable ``ends(family, index, q3_first_rung, q3_last_rung) -> (start_label, end_label)`` for
    joins at the ends of open chains (branches at zeros); ``strain``: the estimated strain of every
    cell (:func:`geometry.strips.flatten_report.cell_strain`), for the flattening report;
    ``min_width``: the contract's minimum width (:mod:`geometry.strips.contract`): a chain narrower
    beyond its tips ends earlier there (:func:`geometry.strips.repair.width_segments`). The report's
    ``repairs`` says, per strip, what was cut or left out.
    """
    pieces = []
    repairs = []
    side_errors, all_errors = [], []
    surface = MeshDistance(V, F)
    # Fold diagonals of every quad of both families at once (one batch of distance queries).
    sizes = [len(r[2]) for r in raw]
    folds = np.split(fold_diagonal(np.concatenate([r[2] for r in raw]), surface), np.cumsum(sizes)[:-1])
    # An optional ninth entry fixes some folds (a fork's cap folds along its line to the zero).
    folds = [d if len(r) < 9 or r[8] is None else np.where(r[8] >= 0, r[8] == 1, d) for r, d in zip(raw, folds)]
    # Optional tenth and eleventh entries: the chain's name (a strip cut into segments where it
    # ends at junctions) and the labels of its two ends (geometry.strips.widths).
    named = [(r[9] if len(r) > 9 else None, r[10] if len(r) > 10 else None) for r in raw]
    raw = [r[:8] for r in raw]
    for (fam, idx, Q3, quad_cell, cells, mid, starts, closed), d02, (name, labels) in zip(raw, folds, named):
        Q2 = flatten_chain(Q3, d02)
        e_side, e_all = flatten_error(Q3, Q2)
        side_errors.append(e_side)
        all_errors.append(e_all)
        rung = np.linalg.norm(Q2[:, 3] - Q2[:, 0], axis=1)
        clearance = 0.02 * float(np.median(rung))
        base = name or f"{fam}{idx}"
        outer = ends(fam, idx, Q3[0][[0, 3]], Q3[-1][[1, 2]]) if ends and not closed else (None, None)
        if labels is not None and not closed:
            outer = labels
        # The contract's repairs (geometry.strips.repair): narrow runs left out or cut at, then
        # each part cut where its flattening would lie on itself.
        unfit = unfit_quads(Q3, Q2, d02)
        segments, dropped = width_segments(Q2, closed, min_width, unfit)
        parts = []  # (a, b, what its first rung is, what its last is)
        fold_cuts = []
        for a, b, k0, k1 in segments:
            inside = starts[(starts > a) & (starts < b)] - a
            cuts = [a + c for c in split_overlapping(Q2[a:b], clearance=clearance, allowed=inside, at_origin=a == 0)]
            fold_cuts += cuts
            bounds = [a] + cuts + [b]
            for p in range(len(bounds) - 1):
                parts.append((bounds[p], bounds[p + 1], k0 if p == 0 else "fold", k1 if p + 2 == len(bounds) else "fold"))
        if dropped or fold_cuts:
            repairs.append(_repair_note(base, Q2, dropped, fold_cuts, min_width))
        n_pieces = len(parts)
        # A loop left out somewhere, or cut at a pinch, is a loop no more: its pieces are an open
        # strip's (their ends at the cut are tips).
        loop = bool(closed) and all(k in ("seam", "fold") for _, _, k0, k1 in parts for k in (k0, k1))
        names = [base] if n_pieces == 1 else [f"{base}{_letters(p)}" for p in range(n_pieces)]
        n_join = 0
        for p, (a, b, k0, k1) in enumerate(parts):
            # Each piece but the one holding the strip's first rung is moved to its lowest corner.
            shift = Q2[a:b].reshape(-1, 2).min(axis=0) if a > 0 else np.zeros(2)
            q2 = Q2[a:b] - shift
            joins = []
            # A join is a rung where two ends meet: the seam of a closed loop (J0), a cut made
            # where the flattening would overlap or at a pinch (J1, J2, ...). Both ends carry the
            # same label. At a gap (a narrow run left out) the part ends on its own.
            if k0 == "seam":
                joins.append(_join(f"{base}.J0", "start", q2[0, 0], q2[0, 3]))
            elif k0 in ("fold", "pinch"):
                joins.append(_join(f"{base}.J{n_join}", "start", q2[0, 0], q2[0, 3]))
            elif k0 == "end" and outer[0]:  # where the strip forks at a zero, or a junction
                joins.append(_join(outer[0], "start", q2[0, 0], q2[0, 3]))
            if k1 == "seam":
                joins.append(_join(f"{base}.J0", "end", q2[-1, 1], q2[-1, 2]))
            elif k1 in ("fold", "pinch"):
                n_join += 1
                joins.append(_join(f"{base}.J{n_join}", "end", q2[-1, 1], q2[-1, 2]))
            elif k1 == "end" and outer[1]:
                joins.append(_join(outer[1], "end", q2[-1, 1], q2[-1, 2]))
            # A crossing goes with the part holding the quad its mark is placed on.
            inside = (mid >= a) & (mid < b)
            piece = Strip(names[p], fam, idx, cells[inside], Q3[a:b], q2, loop, joins,
                          quad_cell=quad_cell[a:b], diag02=d02[a:b])
            piece._mid = mid[inside] - a
            pieces.append(piece)
    # A junction's tip whose partner was left out whole (narrow all along) ends alone: its label
    # would name a tip that is not there.
    count = {}
    for s in pieces:
        for j in s.joins:
            count[j["label"]] = count.get(j["label"], 0) + 1
    for s in pieces:
        s.joins = [j for j in s.joins if not (".T" in j["label"] and count[j["label"]] == 1)]
    # A crossing whose cell one family left out (a narrow run) is no crossing: the other strip
    # passes over bare surface there.
    held = {f: np.zeros(n_cells, bool) for f in "hv"}
    for s in pieces:
        held[s.family][s.cells] = True
    for s in pieces:
        both = held["v" if s.family == "h" else "h"][s.cells]
        if not both.all():
            s.cells, s._mid = s.cells[both], s._mid[both]
    timings["flatten"] = time.perf_counter() - t1
    say(0.6, "weaving: over and under")
    t1 = time.perf_counter()
    chains = [r[4] for r in raw]
    colour, conflicts, odd = plain_weave(n_cells, chains, [r[7] for r in raw], init)
    owner = {"h": np.empty(n_cells, object), "v": np.empty(n_cells, object)}
    for s in pieces:
        owner[s.family][s.cells] = s.id
    # Marks where the surface's normal at each crossing pierces the strip, so both partners' marks
    # stand over one surface point (geometry.strips.marks).
    scene = RayScene(V, F)
    # Per mark, the five quads of its crossing cell on its strip nearest its point.
    Q3 = np.concatenate([s.quads3d for s in pieces])
    Q2 = np.concatenate([s.quads2d for s in pieces])
    D02 = np.concatenate([s.diag02 for s in pieces])
    piece_of = np.concatenate([np.full(len(s.quads3d), i) for i, s in enumerate(pieces)])
    mark_cells = np.concatenate([s.cells for s in pieces])
    mark_key = np.concatenate([i * n_cells + s.quad_cell[s._mid] for i, s in enumerate(pieces)])
    near = candidate_quads(centre_pts[mark_cells], mark_key, piece_of * n_cells + np.concatenate(
        [s.quad_cell for s in pieces]), quad_triangles(Q3, D02))
    at3, at2, _ = meeting_marks(scene, mark_cells, centre_pts, Q3[near], Q2[near], D02[near])
    start = 0
    for s in pieces:
        other = "v" if s.family == "h" else "h"
        over = colour[s.cells] if s.family == "h" else ~colour[s.cells]
        n = len(s.cells)
        s.crossings = crossing_marks(s.cells, at3[start:start + n], at2[start:start + n], owner[other][s.cells], over)
        start += n
        del s._mid
    timings["weave"] = time.perf_counter() - t1
    say(0.8, "measuring the strips")
    t1 = time.perf_counter()
    report = _measure(V, F, pieces, side_errors, all_errors, surface)
    apart = marks_apart(scene, pieces)
    report["flattening"] = flattening_report(pieces, strain)
    report["repairs"] = repairs
    # The rungs' widths per family, tips apart (p5, p95 and their ratio, the spread).
    report["rung_widths_mm"] = width_figures(pieces)
    report["marks_apart_mm"] = {"max": float(apart.max()) if len(apart) else 0.0,
                                "p99": float(np.percentile(apart, 99)) if len(apart) else 0.0,
                                "note": "the two marks of each crossing carried to the mesh (closest points)"}
    timings["measure"] = time.perf_counter() - t1
    return pieces, colour, conflicts, odd, report


def _repair_note(base, Q2, dropped, folds, min_width):
    """What was done to one strip to keep the contract (the report's ``repairs``)."""
    q = np.asarray(Q2, float)
    step = np.linalg.norm(0.5 * (q[:, 1] + q[:, 2]) - 0.5 * (q[:, 0] + q[:, 3]), axis=1)
    area = 0.5 * (np.linalg.norm(q[:, 3] - q[:, 0], axis=1) + np.linalg.norm(q[:, 2] - q[:, 1], axis=1)) * step
    how = []
    pinches = [w for a, b, w, why in dropped if why == "pinch"]
    runs = [(a, b, w) for a, b, w, why in dropped if why == "run"]
    unfit = [(a, b) for a, b, w, why in dropped if why == "unfit"]
    if pinches:
        how.append(f"cut at {len(pinches)} pinch{'es' if len(pinches) > 1 else ''} under {min_width:g} mm "
                   f"({min(pinches):.2f} mm at the narrowest): the pieces meet end to end there, each tapering to it")
    if runs:
        length = sum(float(step[a:b].sum()) for a, b, _ in runs)
        how.append(f"ended earlier: {len(runs)} run{'s' if len(runs) > 1 else ''} narrower than {min_width:g} mm "
                   f"left out ({sum(b - a for a, b, _ in runs)} quads, {length:.1f} mm of strip, "
                   f"{sum(float(area[a:b].sum()) for a, b, _ in runs):.1f} mm2, {min(w for *_, w in runs):.2f} mm at "
                   "the narrowest); the strip ends before and begins again after (a tip of 3 rungs kept on each "
                   "side), the surface is bare there")
    if unfit:
        how.append(f"{len(unfit)} quad{'s' if len(unfit) > 1 else ''} left out whose flattening folds over on itself, "
                   "has no area or cannot keep its sides")
    if folds:
        how.append(f"cut into pieces at {len(folds)} fold{'s' if len(folds) > 1 else ''} (quads {', '.join(map(str, folds))}), "
                   "where its flattening would lie on itself; the pieces join end to end")
    return {"strip": base, "how": "; ".join(how), "pinches": len(pinches), "runs_left_out": len(runs),
            "unfit_quads": len(unfit),
            "quads_left_out": int(sum(b - a for a, b, _ in runs)), "folds": len(folds)}


def _join(label, end, a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return {"label": label, "end": end, "at2d": (0.5 * (a + b)).tolist(), "across": [a.tolist(), b.tolist()]}


def _letters(p: int) -> str:
    s = ""
    p += 1
    while p:
        p, r = divmod(p - 1, 26)
        s = chr(ord("a") + r) + s
    return s


def _measure(V, F, pieces, side_errors, all_errors, surface):
    area_mesh = float(face_areas(V, F).sum())
    area = {"h": 0.0, "v": 0.0}
    samples, nonplanar, widths, lengths = [], [], [], 0.0
    strip_widths = {"h": [], "v": []}
    for s in pieces:
        area[s.family] += float(quad_areas(s.quads3d, s.diag02).sum())
        T = quad_triangles(s.quads3d, s.diag02)  # (n, 2, 3, 3)
        # Samples on the folded paper, where it is farthest from the surface: the triangles'
        # centroids and the midpoints of the long sides and the fold (the corners lie on the mesh;
        # the rungs are the sides of the neighbouring quads too).
        Q = s.quads3d
        fold = np.where(s.diag02[:, None], 0.5 * (Q[:, 0] + Q[:, 2]), 0.5 * (Q[:, 1] + Q[:, 3]))
        samples.append(np.concatenate([T.mean(axis=2), 0.5 * (Q[:, [0, 3]] + Q[:, [1, 2]]), fold[:, None]],
                                      axis=1).reshape(-1, 3))
        nonplanar.append(nonplanarity(s.quads3d))
        q = s.quads2d
        r0 = np.linalg.norm(q[:, 3] - q[:, 0], axis=1)
        r1 = np.linalg.norm(q[:, 2] - q[:, 1], axis=1)
        widths.append(0.5 * (r0 + r1))
        lengths += float(np.linalg.norm(0.5 * (q[:, 1] + q[:, 2]) - 0.5 * (q[:, 0] + q[:, 3]), axis=1).sum())
        strip_widths[s.family].append(float(np.concatenate([r0, r1[-1:]]).mean()))
    fam_of = np.concatenate([np.full(len(x), s.family) for x, s in zip(samples, pieces)])
    dist = surface(np.concatenate(samples))
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    widths = np.concatenate(widths)
    nonplanar = np.concatenate(nonplanar)
    e_side = np.concatenate(side_errors)
    e_all = np.concatenate(all_errors)

    def spread(x):
        x = np.asarray(x)
        return float(x.max() / x.min()) if len(x) and x.min() > 0 else float("inf")

    return {
        "length_mm": lengths,
        "width_mm": {"min": float(widths.min()), "mean": float(widths.mean()), "max": float(widths.max())},
        # max/min over the strips of a family of their mean rung length (measured, flattened).
        "strip_width_spread": {"h": spread(strip_widths["h"]), "v": spread(strip_widths["v"])},
        # Relative error of the quads' edges (the four sides) in the flattening; the unfolded
        # diagonal of a nonplanar quad changes by its nonplanarity (the paper bends there).
        "flatten_error_max": float(e_side.max()),
        "flatten_diagonal_error_max": float(e_all.max()),
        "nonplanarity_max": float(nonplanar.max()),
        "nonplanarity_mean": float(nonplanar.mean()),
        "distance_to_mesh_mm": {"mean": float(dist.mean()), "p99": float(np.percentile(dist, 99)),
                                "max": float(dist.max()), "max_rel_diagonal": float(dist.max() / diag)},
        # The same per family: a family's quads lie over the other's, each should follow the surface.
        "distance_by_family_mm": {f: {"mean": float(dist[fam_of == f].mean()),
                                      "p99": float(np.percentile(dist[fam_of == f], 99)),
                                      "max": float(dist[fam_of == f].max())}
                                  for f in "hv" if np.any(fam_of == f)},
        "coverage": {"h": area["h"] / area_mesh, "v": area["v"] / area_mesh},
        "crossings": int(sum(len(s.cells) for s in pieces if s.family == "h")),
        "quads": {"h": int(sum(len(s.quads3d) for s in pieces if s.family == "h")),
                  "v": int(sum(len(s.quads3d) for s in pieces if s.family == "v"))},
        "surface_area_mm2": area_mesh,
    }
