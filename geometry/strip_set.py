"""From a conformal map to two woven families of flattened strips: the whole strips pipeline.

``build_strips`` chains the steps: strip frame and cut-line levels (:mod:`geometry.strips`), the
crossings and the shared quads (:mod:`geometry.quad_chains`), unfolding (:mod:`geometry.flatten`),
over/under and crossing marks (:mod:`geometry.weave`), and the measurements the report gives.
Maps with up to two periods (quad, annulus, punctured sphere, torus) use the period-adapted frame,
where every leaf closes or ends at the boundary and the cut lines are placed for even widths; maps
with more (higher genus, bordered via the double cover) go through :mod:`geometry.strips_genus`:
evenly spaced cut lines with the periods rounded, leaves traced across the cut, strips that fork
at the zeros.
Lengths are in the units of ``cmap.V`` (millimetres once the stage has scaled the model).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from . import flatten as fl
from . import quad_chains as qc
from . import strips as sp
from .conformal_result import ConformalMap
from .errors import InputError
from .weave import crossing_marks, plain_weave
from scipy.spatial import cKDTree

# The share of the sag tolerance the rungs get when the cut lines are placed by measured sag: a
# quad's fold triangles also bend along the strip and twist, and on the Kitten they stood 7-10%
# further off the surface than the sag of their rungs.
RUNG_SHARE = 0.85

__all__ = ["Strip", "StripSet", "build_strips", "strip_counts"]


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
        return fl.strip_outline(self.quads2d)


@dataclass
class StripSet:
    """Both strip families of a conformal map, with what was measured on them."""

    frame: sp.StripFrame
    levels_s: np.ndarray
    levels_t: np.ndarray
    crossings: qc.Crossings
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


def _extent(edges, w):
    return float(np.sum(w * np.diff(edges)))


def strip_counts(frame, dens_t, dens_s, strips=None, strips_v=None, width=None):
    """The number of h and v strips from the user's counts or from a target width.

    Without ``strips_v`` the v count gives the v strips the same mean width as the h strips. Counts
    chosen from a width are made even where the other family's strips close up (a closed strip
    crossing an odd number of strips cannot alternate over and under).

    Returns
    -------
    n_h, n_v : int
    """
    ext_t, ext_s = _extent(*dens_t), _extent(*dens_s)
    for name, value in (("--strips", strips), ("--strips-v", strips_v)):
        if value is not None and int(value) < 1:
            raise InputError(f"{name} must be at least 1, got {value}")
    if width is not None and not width > 0:
        raise InputError(f"--width must be positive, got {width}")

    def from_width(extent, even):
        n = max(1, int(round(extent / width)))
        if even and n % 2:
            n = n + 1 if extent / width >= n else max(2, n - 1)
        return n

    if strips is None and width is None:
        raise InputError("give the number of strips or a strip width", hint="use --strips N or --width MM")
    n_h = int(strips) if strips is not None else from_width(ext_t, frame.periodic_t)
    if strips_v is not None:
        n_v = int(strips_v)
    elif width is not None:
        n_v = from_width(ext_s, frame.periodic_s)
    else:
        n_v = max(1, int(round(ext_s / (ext_t / n_h))))
        if frame.periodic_s and n_v % 2:
            n_v += 1
    for name, n, wraps in (("h", n_h, frame.periodic_t), ("v", n_v, frame.periodic_s)):
        # A family whose strips follow each other around the surface (a periodic coordinate) needs
        # at least 3: with fewer, its cut lines cut the surface into halves (or not at all), and the
        # quads are chords across half the surface.
        if wraps and n < 3:
            raise InputError(f"{n} {name} strip(s) cannot go around this surface: a family that wraps "
                             "around needs at least 3", hint="ask for at least 3 strips in each family")
    if n_h * n_v > 250_000:
        raise InputError(f"{n_h} x {n_v} strips make {n_h * n_v} crossings, more than anyone can weave",
                         hint="use fewer strips or a larger --width")
    return n_h, n_v


def build_strips(cmap: ConformalMap, strips=None, strips_v=None, *, width=None, equalize="sag",
                 sag: float = 0.01, tolerance: float | None = 0.004, max_sub: int = 12,
                 progress=None) -> StripSet:
    """Cut a conformally mapped mesh into two woven families of flattened strips.

    Parameters
    ----------
    cmap : ConformalMap
        Its ``V`` in the units the results should have (millimetres).
    strips, strips_v : int, optional
        Number of h (v) strips. See :func:`strip_counts`.
    width : float, optional
        Target strip width, used for the counts not given.
    equalize : {"sag", "mean", "max", False}
        How the cut lines are spaced: ``"sag"`` (default) gives the strips even mean widths except
        where the surface bends so much across a strip that its flat quads would stand more than
        ``sag`` off it: there the strips are narrower (:func:`geometry.strips.capped_density`; the
        report's ``sag_limit`` says how many strips the tolerance needs and where it narrowed them);
        ``"mean"`` even mean widths whatever the curvature;
        ``"max"`` even greatest widths (narrower strips where the conformal map stretches most, so
        the quads stay closer to the surface, at the price of a wider spread of mean widths);
        False the paper's even conformal steps.
    sag : float
        For ``equalize="sag"``: the greatest estimated distance of a strip's quads from the surface
        across the strip, as a fraction of the bounding-box diagonal. The estimate (curvature across
        the strip times width squared over 8) leaves out the sag along the strip: 0.01 measured
        0.69% on the Sophie face at 24 strips per family and 0.78% at 40. When the count cannot
        meet the estimate, the estimate is no guide (it grows without bound where a strip is as
        wide as the surface is round, while the true sag stays below the size of the feature): the
        family's cut lines are then placed by the measured sag of the strips' rungs on a grid of
        surface points (``sag_limit.placement == "measured"``): each strip within 85% of ``sag``
        (the rest for the quads' bending along the strip) and otherwise as even as possible, or, if
        the count cannot keep that, at the smallest sag it can keep (``tolerance_used_rel_diagonal``).
        On the Kitten at 24 per family this took the quads from 2.9% to 1.3% of the diagonal.
    tolerance : float or None
        Cut crossing cells into quads short enough along the strip that each quad's chord stays
        within about this fraction of the bounding-box diagonal from the surface (estimated from the
        surface's curvature). None: only the aspect rule (quads at most 1.5 times as long as wide).
    max_sub : int
        At most this many quads per crossing cell along a strip (1: one quad per crossing, the
        corners all at crossings).
    progress : callable, optional
        ``progress(fraction, message)``.

    Returns
    -------
    strip_set : StripSet
    """
    say = progress or (lambda f, m: None)
    if equalize is True:
        equalize = "mean"
    if equalize not in ("sag", "mean", "max", False, None):
        raise InputError(f"equalize must be 'sag', 'mean', 'max' or False, got {equalize!r}")
    if equalize == "sag" and not (sag is not None and sag > 0):
        raise InputError(f"sag must be a positive fraction of the diagonal, got {sag!r}")
    t0 = time.perf_counter()
    timings = {}
    V = np.asarray(cmap.V, float)
    F = np.asarray(cmap.F, np.int64)
    periods = np.asarray(cmap.periods, complex).ravel()
    periods = periods[np.abs(periods) > 1e-12 * max(1.0, float(np.abs(cmap.uv).max()))]
    # Two periods make a lattice (a torus) only when they are independent; two along one line
    # (a bordered surface whose boundaries are all leaves, e.g. a pair of pants) have no frame in
    # which both families close: trace those like higher genus.
    collinear = len(periods) == 2 and abs((np.conj(periods[0]) * periods[1]).imag) < (
        1e-6 * abs(periods[0]) * abs(periods[1]))
    if len(periods) > 2 or collinear or cmap.case in ("higher_genus", "bordered"):
        return _build_genus_strips(cmap, strips, strips_v, width, say, t0)
    frame = sp.strip_frame(cmap)
    st = sp.st_coordinates(cmap, frame)
    bins = int(np.clip(np.sqrt(len(F)) / 2, 32, 512))
    dens_t = sp.width_density(V, F, st, frame, axis=1, bins=bins)
    dens_s = sp.width_density(V, F, st, frame, axis=0, bins=bins)
    n_h, n_v = strip_counts(frame, dens_t, dens_s, strips, strips_v, width)
    levels = {}
    width_spread = {}
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    tol = None if tolerance is None else float(tolerance) * diag
    kappa = sp.face_curvature(V, F) if tol else None
    sag_info = {}
    shape = sp.shape_operator(V, F) if equalize == "sag" else None
    for fam, axis, n, (lo, hi), per, dens in (("h", 1, n_h, frame.t_range, frame.periodic_t, dens_t),
                                             ("v", 0, n_v, frame.s_range, frame.periodic_s, dens_s)):
        uniform = sp.place_levels(lo, hi, n, per)
        if equalize == "sag":
            edges, rho = sp.sag_density(V, F, st, frame, axis, float(sag) * diag, bins, S=shape)
            d, needed, capped = sp.capped_density(n, edges, dens[1], rho)
            if needed <= n:
                # The estimate is safe and can be met: even widths, narrowed where it says.
                chosen = sp.place_levels(lo, hi, n, per, edges, d)
                sag_info[fam] = {"strips_needed": round(needed, 1), "narrowed_fraction": round(capped, 3),
                                 "placement": "estimate"}
            else:
                # It cannot: the strips are as wide as the surface is round (a neck, a body on a
                # thin handle), where k w^2 / 8 grows without bound while the true sag of a rung
                # cannot exceed the size of the feature, so the estimate narrows the wrong strips.
                # Place the cut lines by the measured sag of their rungs instead (minimax).
                chosen, sag_info[fam] = _sag_levels(V, F, st, frame, axis, n, RUNG_SHARE * float(sag) * diag,
                                                    diag, dens)
                sag_info[fam]["strips_needed_estimated"] = round(needed, 1)
        elif equalize == "max":
            chosen = sp.place_levels(lo, hi, n, per, *sp.width_density(V, F, st, frame, axis, bins, power=np.inf))
        elif equalize:
            chosen = sp.place_levels(lo, hi, n, per, *dens)
        else:
            chosen = uniform
        wu = sp.estimated_widths(uniform, per, hi - lo, *dens)
        wc = sp.estimated_widths(chosen, per, hi - lo, *dens)
        levels[fam] = chosen
        width_spread[fam] = {"conformal_steps": float(wu.max() / max(wu.min(), 1e-300)),
                             "placed": float(wc.max() / max(wc.min(), 1e-300))}
    # The measured placement may put a closed family's first cut line anywhere in its period: move
    # the frame's origin onto it, so the levels start at 0 as the crossings and the refinement expect.
    shift = {fam: float(levels[fam][0] - lo) if per else 0.0
             for fam, (lo, _), per in (("h", frame.t_range, frame.periodic_t), ("v", frame.s_range, frame.periodic_s))}
    if shift["h"] or shift["v"]:
        frame = dataclasses.replace(frame, origin=frame.origin + shift["v"] * frame.e1 + shift["h"] * frame.e2)
        st = sp.st_coordinates(cmap, frame)
        for fam in "hv":
            levels[fam] = levels[fam] - shift[fam]
            levels[fam][0] = 0.0
    timings["levels"] = time.perf_counter() - t0
    say(0.2, "locating the crossings of the cut lines")
    t1 = time.perf_counter()
    ps, pt = frame.periodic_s, frame.periodic_t
    cr = qc.locate_crossings(V, F, st, frame, levels["v"], levels["h"])
    C = qc.cell_corners(cr.pid, ps, pt)
    nv, nh = C.shape[:2]
    centres = qc.locate_crossings(V, F, st, frame, _midpoints(levels["v"], ps), _midpoints(levels["h"], pt))
    if tol:
        k_cell = np.maximum(kappa[cr.face[C]].max(axis=-1), kappa[centres.face[centres.pid]])
        max_len = np.sqrt(8 * tol / np.maximum(k_cell, 1e-300))
    else:
        max_len = None
    m_h, m_v = _subdivision(cr.points[C], max_sub, max_len)
    sub_s, off_s = _refine(levels["v"], m_h, ps)
    sub_t, off_t = _refine(levels["h"], m_v, pt)
    # The h strips' quads end on the h cut lines at refined s; the v strips' on the v cut lines at
    # refined t. The refined levels hold the crossing levels bit for bit, so both grids locate the
    # very same crossing points: the corners the two families share.
    grid_h = qc.locate_crossings(V, F, st, frame, sub_s, levels["h"])
    grid_v = qc.locate_crossings(V, F, st, frame, levels["v"], sub_t)
    timings["crossings"] = time.perf_counter() - t1
    say(0.4, "unfolding the strips")
    t1 = time.perf_counter()
    Ch = qc.cell_corners(grid_h.pid, ps, pt)  # (sum m_h, nh, 4)
    Cv = qc.cell_corners(grid_v.pid, ps, pt)  # (nv, sum m_v, 4)
    parent_s = np.repeat(np.arange(nv), m_h)
    parent_t = np.repeat(np.arange(nh), m_v)
    mid_s = off_s[:nv] + m_h // 2  # the quad holding (or starting at) each cell's centre
    mid_t = off_t[:nh] + m_v // 2
    raw = []  # (family, index, quads3d, quad -> cell, cells, centre quads, cut points, closed)
    for k in range(nh):
        raw.append(("h", k, grid_h.points[Ch[:, k]], parent_s * nh + k, np.arange(nv) * nh + k, mid_s,
                    off_s[:nv], ps))
    for j in range(nv):
        raw.append(("v", j, grid_v.points[Cv[j][:, [1, 2, 3, 0]]], j * nh + parent_t, j * nh + np.arange(nh),
                    mid_t, off_t[:nh], pt))
    centre_pts = centres.points[centres.pid].reshape(-1, 3)  # cell order j * nh + k
    pieces, colour, conflicts, odd, report = _assemble(V, F, raw, centre_pts, nv * nh, say, timings, t1)
    report["subdivision"] = {"h": [int(x) for x in m_h], "v": [int(x) for x in m_v],
                             "note": "quads per crossing cell along the h (v) strips, per cell column (row)"}
    report.update({
        "h": int(nh), "v": int(nv),
        "pieces": {"h": sum(s.family == "h" for s in pieces), "v": sum(s.family == "v" for s in pieces)},
        "closed": {"h": bool(frame.periodic_s), "v": bool(frame.periodic_t)},
        "crossing_angle_deg": frame.crossing_angle_deg,
        "width_spread": {**width_spread, "equalized": equalize if equalize else False,
                         "note": "max/min of the strips' mean widths, estimated from the conformal factor, "
                                 "for evenly spaced conformal levels and for the levels used"},
        **({"sag_limit": {**sag_info, "tolerance_rel_diagonal": float(sag),
                          "note": "even mean widths except where the surface bends so much across a strip "
                                  "that it must be narrower to stay within the tolerance (estimated from "
                                  "the curvature across the strips); strips_needed: the fewest strips that "
                                  "keep every strip within it; narrowed_fraction: the share of the family's "
                                  "range where the strips were narrowed. placement: 'estimate' where the "
                                  "estimate can be met, else 'measured': the cut lines placed by the "
                                  "measured sag of the strips' rungs (strips_needed then counts measured "
                                  "strips within 85% of the tolerance, strips_needed_estimated what the "
                                  "estimate asked; tolerance_used_rel_diagonal: the rungs' sag allowed, "
                                  "raised when the count cannot keep the tolerance)"}} if sag_info else {}),
        "weave": {"conflicts": len(conflicts), "odd_cycles": [raw[i][0] + str(raw[i][1]) for i in odd],
                  "resolution": ("none needed" if not conflicts else
                                 "each odd loop passes over (or under) two crossings in a row at its seam, "
                                 "where it is cut open; both crossings are marked")},
        "snapped_crossings": int(cr.snapped.sum()),
    })
    timings["total"] = time.perf_counter() - t0
    report["timings_s"] = {k: round(v, 4) for k, v in timings.items()}
    say(1.0, "strips ready")
    return StripSet(frame, levels["v"], levels["h"], cr, C, pieces, colour.reshape(nv, nh), report, V, F, st,
                    centre_pts.reshape(nv, nh, 3))


def _assemble(V, F, raw, centre_pts, n_cells, say, timings, t1, ends=None, init=None):
    """Unfold, split, weave, mark and measure strip chains.

    ``raw``: per chain ``(family, index, quads3d, quad -> cell, cells, centre quad per cell, first
    quad per cell, closed[, forced folds: (n,) int8, -1 free, 1 along 0-2, 0 along 1-3])``;
    ``centre_pts``: the mark point of every cell; ``ends``: optional
    callable ``ends(family, index, q3_first_rung, q3_last_rung) -> (start_label, end_label)`` for
    joins at the ends of open chains (branches at zeros).
    """
    pieces = []
    side_errors, all_errors = [], []
    surface = qc.MeshDistance(V, F)
    # Fold diagonals of every quad of both families at once (one batch of distance queries).
    sizes = [len(r[2]) for r in raw]
    folds = np.split(qc.fold_diagonal(np.concatenate([r[2] for r in raw]), surface), np.cumsum(sizes)[:-1])
    # An optional ninth entry fixes some folds (a fork's cap folds along its line to the zero).
    folds = [d if len(r) < 9 or r[8] is None else np.where(r[8] >= 0, r[8] == 1, d) for r, d in zip(raw, folds)]
    raw = [r[:8] for r in raw]
    for (fam, idx, Q3, quad_cell, cells, mid, starts, closed), d02 in zip(raw, folds):
        Q2 = fl.flatten_chain(Q3, d02)
        e_side, e_all = fl.flatten_error(Q3, Q2)
        side_errors.append(e_side)
        all_errors.append(e_all)
        rung = np.linalg.norm(Q2[:, 3] - Q2[:, 0], axis=1)
        cuts = fl.split_overlapping(Q2, clearance=0.02 * float(np.median(rung)), allowed=starts[1:])
        bounds = [0] + cuts + [len(Q3)]
        base = f"{fam}{idx}"
        n_pieces = len(bounds) - 1
        outer = ends(fam, idx, Q3[0][[0, 3]], Q3[-1][[1, 2]]) if ends and not closed else (None, None)
        names = [base] if n_pieces == 1 else [f"{base}{_letters(p)}" for p in range(n_pieces)]
        for p in range(n_pieces):
            a, b = bounds[p], bounds[p + 1]
            shift = Q2[a:b].reshape(-1, 2).min(axis=0) if p > 0 else np.zeros(2)
            q2 = Q2[a:b] - shift
            joins = []
            # A join is a rung where two ends meet: the seam of a closed loop (J0) or a cut made
            # where the flattening would overlap (J1, J2, ...). Both ends carry the same label.
            if p > 0 or closed:
                joins.append(_join(f"{base}.J{p}" if p > 0 else f"{base}.J0", "start", q2[0, 0], q2[0, 3]))
            elif outer[0]:  # where the strip forks at a zero
                joins.append(_join(outer[0], "start", q2[0, 0], q2[0, 3]))
            if p + 1 < n_pieces or closed:
                joins.append(_join(f"{base}.J{p + 1}" if p + 1 < n_pieces else f"{base}.J0", "end",
                                   q2[-1, 1], q2[-1, 2]))
            elif outer[1]:
                joins.append(_join(outer[1], "end", q2[-1, 1], q2[-1, 2]))
            inside = (starts >= a) & (starts < b)
            piece = Strip(names[p], fam, idx, cells[inside], Q3[a:b], q2, bool(closed), joins,
                          quad_cell=quad_cell[a:b], diag02=d02[a:b])
            piece._mid = mid[inside] - a
            pieces.append(piece)
    timings["flatten"] = time.perf_counter() - t1
    say(0.6, "weaving: over and under")
    t1 = time.perf_counter()
    chains = [r[4] for r in raw]
    colour, conflicts, odd = plain_weave(n_cells, chains, [r[7] for r in raw], init)
    owner = {"h": np.empty(n_cells, object), "v": np.empty(n_cells, object)}
    for s in pieces:
        owner[s.family][s.cells] = s.id
    at3, at2 = _project_marks(centre_pts[np.concatenate([s.cells for s in pieces])],
                              np.concatenate([s.quads3d[s._mid] for s in pieces]),
                              np.concatenate([s.quads2d[s._mid] for s in pieces]),
                              np.concatenate([s.diag02[s._mid] for s in pieces]))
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
    timings["measure"] = time.perf_counter() - t1
    return pieces, colour, conflicts, odd, report


def _sag_levels(V, F, st, frame, axis, n, tol, diag, dens, curves: int = 128, per_strip: int = 12):
    """Cut lines of one family: even mean widths except where the measured sag needs narrower strips.

    The surface is sampled on a grid: ``per_strip`` levels per strip across the family (spaced by
    the mean and the greatest width along each level) at ``curves`` places along its leaves;
    :func:`geometry.strips.chord_sag_table` measures how far the surface stands off the rungs of
    every strip of the grid, and :func:`geometry.strips.minimax_levels` places the cut lines.
    """
    per = frame.periodic_t if axis == 1 else frame.periodic_s
    lo, hi = frame.t_range if axis == 1 else frame.s_range
    plo, phi_ = frame.s_range if axis == 1 else frame.t_range
    pper = frame.periodic_s if axis == 1 else frame.periodic_t
    bins = int(np.clip(per_strip * n, 96, 768))
    # Grid levels spaced by the greatest width along each level as much as by the mean: fine where
    # some leaf crosses a region of large conformal factor, where the narrow strips go.
    e_a, a_max = sp.width_density(V, F, st, frame, axis, 4 * bins, power=np.inf)
    _, a_mean = sp.width_density(V, F, st, frame, axis, 4 * bins)
    knots = sp.place_levels(lo, hi, bins, False, e_a, a_max / a_max.sum() + a_mean / a_mean.sum())
    across = knots[:-1] if per else knots
    # The curves along the leaves, spaced by the leaves' greatest length (the widest point of the
    # other family's density) as much as by their mean: where the conformal factor peaks (a body on
    # a thin handle is a small disk of the conformal image) the strips are widest and sag most.
    e_o, w_max = sp.width_density(V, F, st, frame, 1 - axis, 4 * curves, power=np.inf)
    _, w_mean = sp.width_density(V, F, st, frame, 1 - axis, 4 * curves)
    mix = w_max / w_max.sum() + w_mean / w_mean.sum()
    along = sp.place_levels(plo, phi_, curves, pper, e_o, mix)
    if not pper:  # the curves inside the bounded range, off its ends
        along = _midpoints(along, False)
    g = qc.locate_crossings(V, F, st, frame, along, across) if axis == 1 else \
        qc.locate_crossings(V, F, st, frame, across, along)
    P = g.points[g.pid] if axis == 1 else g.points[g.pid].transpose(1, 0, 2)  # (curves, levels, 3)
    lengths = np.unique(np.rint(np.geomspace(1, min(8 * per_strip, bins // 2 if per else bins), 14)).astype(np.int64))
    table = sp.chord_sag_table(P, per, lengths)
    edges, w = dens
    W = np.concatenate([[0.0], np.cumsum(w * np.diff(edges))])
    cum = np.interp(knots, edges, W)
    levels, info = sp.minimax_levels(table, lengths, knots, cum, n, per, tol)
    return levels, {"strips_needed": info["strips_needed"], "narrowed_fraction": round(info["narrowed_fraction"], 3),
                    "placement": "measured", "tolerance_used_rel_diagonal": round(info["tolerance_used"] / diag, 5)}


def _subdivision(Qc, max_sub, max_len=None):
    """Quads per crossing cell along the h strips (per column) and the v strips (per row).

    A cell much longer than wide is cut so its quads are at most about 1.5 times as long as wide,
    and (with ``max_len : (n_v, n_h)``) at most ``max_len`` long, where the surface bends: short
    quads follow the surface and the leaf's length closely.
    """
    along_s = 0.5 * (np.linalg.norm(Qc[..., 1, :] - Qc[..., 0, :], axis=-1)
                     + np.linalg.norm(Qc[..., 2, :] - Qc[..., 3, :], axis=-1))
    along_t = 0.5 * (np.linalg.norm(Qc[..., 3, :] - Qc[..., 0, :], axis=-1)
                     + np.linalg.norm(Qc[..., 2, :] - Qc[..., 1, :], axis=-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(along_t > 0, along_s / np.maximum(along_t, 1e-300), 1.0)
    ratio = np.nan_to_num(ratio, nan=1.0, posinf=float(max_sub) * 1.5)
    need_h = ratio / 1.5
    need_v = 1.0 / np.maximum(ratio, 1e-12) / 1.5
    if max_len is not None:
        need_h = np.maximum(need_h, along_s / max_len)
        need_v = np.maximum(need_v, along_t / max_len)
    m_h = np.clip(np.ceil(need_h.max(axis=1)), 1, max_sub).astype(np.int64)
    m_v = np.clip(np.ceil(need_v.max(axis=0)), 1, max_sub).astype(np.int64)
    return m_h, m_v


def _refine(levels, m, periodic):
    """Levels with ``m[c]`` equal steps in cell ``c``; ``off[c]``: the refined index of level ``c``."""
    levels = np.asarray(levels, float)
    nxt = np.append(levels[1:], levels[0] + 1.0) if periodic else levels[1:]
    parts = [levels[c] + (nxt[c] - levels[c]) * np.arange(m[c]) / m[c] for c in range(len(nxt))]
    off = np.concatenate([[0], np.cumsum(m)])
    sub = np.concatenate(parts + ([] if periodic else [levels[-1:]]))
    for c in range(len(nxt)):  # the crossing levels themselves, bit for bit
        sub[off[c]] = levels[c]
    return sub, off


def _midpoints(levels, periodic):
    levels = np.asarray(levels, float)
    nxt = np.append(levels[1:], levels[0] + 1.0) if periodic else levels[1:]
    return 0.5 * (levels[:len(nxt)] + nxt)


def _project_marks(points, Q3, Q2, diag02):
    """Closest point of each quad (its two fold triangles) to each point, in 3D and flattened."""
    T3 = qc.quad_triangles(Q3, diag02)
    T2 = qc.quad_triangles(Q2, diag02)
    best3 = np.zeros((len(points), 3))
    best2 = np.zeros((len(points), 2))
    best_d = np.full(len(points), np.inf)
    for i in range(2):
        X, lam = qc.closest_point_triangle(points, T3[:, i, 0], T3[:, i, 1], T3[:, i, 2])
        d = np.linalg.norm(X - points, axis=1)
        better = d < best_d
        best_d = np.where(better, d, best_d)
        best3[better] = X[better]
        best2[better] = np.einsum("pc,pcd->pd", lam, T2[:, i])[better]
    return best3, best2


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
    area_mesh = float(sp._face_areas(V, F).sum())
    area = {"h": 0.0, "v": 0.0}
    samples, nonplanar, widths, lengths = [], [], [], 0.0
    strip_widths = {"h": [], "v": []}
    for s in pieces:
        area[s.family] += float(qc.quad_areas(s.quads3d, s.diag02).sum())
        T = qc.quad_triangles(s.quads3d, s.diag02)  # (n, 2, 3, 3)
        # Samples on the folded paper, where it is farthest from the surface: the triangles'
        # centroids and the midpoints of the long sides and the fold (the corners lie on the mesh;
        # the rungs are the sides of the neighbouring quads too).
        Q = s.quads3d
        fold = np.where(s.diag02[:, None], 0.5 * (Q[:, 0] + Q[:, 2]), 0.5 * (Q[:, 1] + Q[:, 3]))
        samples.append(np.concatenate([T.mean(axis=2), 0.5 * (Q[:, [0, 3]] + Q[:, [1, 2]]), fold[:, None]],
                                      axis=1).reshape(-1, 3))
        nonplanar.append(qc.nonplanarity(s.quads3d))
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


def _build_genus_strips(cmap, strips, strips_v, width, say, t0):
    """Strips of a map with more than two periods (genus >= 2): traced leaves, branching at zeros.

    See :mod:`geometry.strips_genus`. Cut lines are evenly spaced (the same spacing in both
    directions); the numbers of strips follow from it. Uneven spacing cannot close around the
    incommensurate periods, so the widths are evened by the map's choice of form instead
    (:mod:`geometry.form_choice`); ``width_spread`` reports it.
    """
    from .strips_genus import genus_grid
    timings = {}
    V = np.asarray(cmap.V, float)
    F = np.asarray(cmap.F, np.int64)
    uv = cmap.uv
    z = uv.reshape(-1)
    area_c = 0.5 * np.abs(((uv[:, 1] - uv[:, 0]).conjugate() * (uv[:, 2] - uv[:, 0])).imag).sum()
    area_p = float(sp._face_areas(V, F).sum())
    if width is not None:
        if not width > 0:
            raise InputError(f"--width must be positive, got {width}")
        h = float(width) / np.sqrt(area_p / area_c)  # conformal spacing of a strip of that width
    else:
        if strips is None:
            raise InputError("give the number of strips or a strip width", hint="use --strips N or --width MM")
        n1 = int(strips)
        n2 = int(strips_v) if strips_v is not None else n1
        if n1 < 1 or n2 < 1:
            raise InputError(f"the number of strips must be at least 1, got {n1} and {n2}")
        # Spacing so that the crossings number about n1 * n2 (square cells in the conformal image).
        h = float(np.sqrt(area_c / (n1 * n2)))
    if area_c / (h * h) > 250_000:
        raise InputError("so many strips make more crossings than anyone can weave",
                         hint="use fewer strips or a larger --width")
    from .strips_genus import independent_periods
    h_s, h_t, odd_periods = _even_spacing(independent_periods(cmap.periods), h)
    say(0.2, "tracing the leaves")
    t1 = time.perf_counter()
    g = genus_grid(V, F, uv, h_s, h_t, cmap.periods)
    timings["crossings"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    P, E, N, C = g["points"], g["east"], g["north"], g["cells"]
    if len(C) == 0:
        raise InputError("no strip crossing closes at this spacing", hint="ask for more strips")
    nxt = {"h": _next_by_side(C, (1, 2), (0, 3)), "v": _next_by_side(C, (3, 2), (0, 1))}
    raw = []
    counts = {}
    for fam, order in (("h", [0, 1, 2, 3]), ("v", [1, 2, 3, 0])):
        chains, closed = _chains(nxt[fam])
        counts[fam] = len(chains)
        for i, (cells, cl) in enumerate(zip(chains, closed)):
            n = len(cells)
            raw.append((fam, i, P[C[cells][:, order]], cells, cells, np.arange(n), np.arange(n), cl))
    centre_pts = P[C].mean(axis=1)
    zeros = V[np.asarray(cmap.zero_vertices, np.int64)] if len(cmap.zero_vertices) else np.zeros((0, 3))
    raw, capped = _cap_forks(raw, C, g["kind"], P, zeros)
    fills, zero_fills = _boundary_fills(C, g["kind"], P, int(g["crossings"]), g["boundary_edge"], V, F, zeros)
    raw, _ = _fill_boundary(raw, C, fills)

    def ends(fam, idx, first_rung, last_rung):
        # An open chain on a closed surface ends where the leaves fork: at the zero nearest its end.
        if len(zeros) == 0:
            return None, None
        out = []
        for rung in (first_rung, last_rung):
            d = np.linalg.norm(zeros - rung.mean(axis=0), axis=1)
            k = int(np.argmin(d))
            near = d[k] < 3 * np.linalg.norm(rung[1] - rung[0])  # a boundary end is no fork
            out.append(f"{fam}.Z{k + 1}" if near else None)
        return tuple(out)

    # Start the weave from the parity of the cells' labels: its conflicts lie along the cut graph,
    # where the labels jump by an odd number, instead of wherever a breadth-first search closes.
    lab = g["cell_label"]
    init = (lab[:, 0] + lab[:, 1]) % 2 == 0
    pieces, colour, conflicts, odd, report = _assemble(V, F, raw, centre_pts, len(C), say, timings, t1, ends,
                                                       init)
    frame = sp.StripFrame(0j, complex(h_s), 1j * h_t, False, False, (0.0, 0.0), (0.0, 0.0))
    closed_fam = {f: any(r[7] for r in raw if r[0] == f) for f in "hv"}
    n_cross = int(g["crossings"])
    full = int((g["kind"] == 0).sum())
    branch = n_cross - int((E >= 0).sum()) - int((N >= 0).sum()) + full  # Euler count of the closed cells
    report.update({
        "h": counts["h"], "v": counts["v"],
        "pieces": {"h": sum(s.family == "h" for s in pieces), "v": sum(s.family == "v" for s in pieces)},
        "closed": closed_fam,
        "crossing_angle_deg": 90.0,
        "branching": {"zeros": int(len(zeros)),
                      # Cells the quads leave open: Euler characteristic minus what the quads count.
                      "open_cells": int(_euler_of(cmap) - branch) if full == len(C) else None,
                      "boundary_cells": int(len(C) - full),
                      "capped": int(capped),
                      # Boundary cells whose quads follow the boundary curve (not its chord), and
                      # of those the ones that close a zero's neighbourhood reaching the boundary.
                      "boundary_filled": int(len(fills)),
                      "boundary_filled_at_zeros": int(zero_fills),
                      "note": "strips end where the leaves fork around a zero; the pieces that meet at "
                              "zero k carry the join label h.Zk (v.Zk). The cell around a zero does not "
                              "close: 'capped' of them are closed by the forking strips' end quads, "
                              "fanned from the zero (each family covers the cell by itself); the "
                              "others are left open (their area is what coverage misses)"},
        "period_rounding": {"largest_change_spacings": round(g["rounding"], 4),
                            # strip widths per strip width the leaves turn by (99th percentile)
                            "correction_slope_p99": round(float(g["slope"] * h * np.sqrt(area_p / area_c)), 4),
                            "odd_periods": int(odd_periods),
                            "note": "the periods were rounded to whole strip spacings so the cut lines close; "
                                    "the harmonic correction bends the leaves by this much"},
        "spacing_conformal": {"u": h_s, "v": h_t},
        "width_spread": _genus_width_spread(cmap, report, pieces),
        "weave": {"conflicts": len(conflicts), "odd_cycles": [raw[i][0] + str(raw[i][1]) for i in odd],
                  "resolution": ("none needed" if not conflicts else
                                 "where a loop crosses an odd number of strips it passes over (or under) two "
                                 "crossings in a row at its seam; both crossings are marked")},
        "snapped_crossings": 0,
    })
    timings["total"] = time.perf_counter() - t0
    report["timings_s"] = {k: round(v, 4) for k, v in timings.items()}
    say(1.0, "strips ready")
    cr = qc.Crossings(P, np.arange(len(P))[:, None], np.full(len(P), -1), np.zeros((len(P), 3)),
                      np.zeros(len(P), bool))
    return StripSet(frame, None, None, cr, C, pieces, colour, report, V, F, None, centre_pts)


def _local_width_ratio(pieces, fam):
    """p95 / p5 of a family's flattened quad widths (mean of the two rungs), weighted by area."""
    w, a = [], []
    for s in pieces:
        if s.family == fam and len(s.quads2d):
            q = s.quads2d
            wq = 0.5 * (np.linalg.norm(q[:, 3] - q[:, 0], axis=1) + np.linalg.norm(q[:, 2] - q[:, 1], axis=1))
            w.append(wq)
            a.append(wq * np.linalg.norm(0.5 * (q[:, 1] + q[:, 2] - q[:, 0] - q[:, 3]), axis=1))
    if not w:
        return None
    w, a = np.concatenate(w), np.concatenate(a)
    order = np.argsort(w)
    c = np.cumsum(a[order])
    lo, hi = (w[order[min(np.searchsorted(c, p * c[-1]), len(w) - 1)]] for p in (0.05, 0.95))
    return round(float(hi / lo), 4) if lo > 0 else None


def _genus_width_spread(cmap, report, pieces):
    """The higher-genus width report: evenly spaced cut lines, widths evened by the choice of form.

    ``before``/``after`` are the widest over the narrowest local strip width (5th to 95th area
    percentile of ``1 / |zeta|``) of the default form and of the chosen one; one factor sets the
    widths of both families, so the estimate is the same for h and v. ``measured`` is the max/min
    of the built strips' mean widths per family and ``measured_local`` the p95/p5 of their
    flattened quads' widths (area-weighted; the leaves' rounding correction and the tapered quads
    at forks count in it), both with the form the map used.
    """
    fc = cmap.info.get("form_choice")
    measured = report.get("strip_width_spread")
    local = {f: _local_width_ratio(pieces, f) for f in "hv"}
    if fc is None:
        return {"equalized": False, "measured": measured, "measured_local": local,
                "note": "evenly spaced cut lines (higher genus); the form was not chosen for even widths"}
    est = {"before": round(fc["width_ratio"]["before"], 4), "after": round(fc["width_ratio"]["after"], 4)}
    return {"equalized": "form", "h": dict(est), "v": dict(est), "measured": measured, "measured_local": local,
            "coefficients": fc["coefficients"],
            "note": "evenly spaced cut lines (higher genus: level sets of the periods cannot be spaced "
                    "unevenly); the holomorphic form is chosen over CP^(g-1) for the least 5-95% "
                    "spread of 1/|zeta|; before/after = p95/p5 of the local width with the default "
                    "(most uniform |zeta|^2) form and with the chosen one, the same for both families"}


def _open_loops(C):
    """Loops of points around the holes the closed cells leave (each in the cells' direction).

    ``C : (c, 4)`` counter-clockwise cells. An edge used by one cell only bounds a hole; following
    those edges head to tail gives each hole's boundary. Points where the walk would branch (two
    holes touching) end the walk: such a loop is returned open and is not capped.
    """
    a = C.ravel()
    b = np.roll(C, -1, axis=1).ravel()
    P = int(C.max()) + 1
    key = np.minimum(a, b) * P + np.maximum(a, b)
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    once = cnt[inv] == 1
    nxt = {}
    branching = set()
    for x, y in zip(a[once].tolist(), b[once].tolist()):
        if x in nxt:
            branching.add(x)
        nxt[x] = y
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, x = [], start
        while x in nxt and x not in seen:
            seen.add(x)
            loop.append(x)
            x = nxt[x]
        if x == start and not branching.intersection(loop):
            loops.append(loop)
    return loops


def _cap_forks(raw, C, kind, P, zeros):
    """Close the hole the quads leave around each zero with the fork's caps.

    Around a zero of the form the cell does not close: the closed cells leave a polygon of
    crossings (8 for a simple zero) whose sides are, in turn, the end rungs of h and of v strips.
    Fan it from the zero: triangle ``i`` joins side ``i`` and the zero. Each family takes every
    triangle once: a strip ending at side ``i`` gets triangle ``i`` and those of the other
    family's sides that follow it around the loop (usually one), as quads folded along the lines
    to the zero (the last one a triangle when the count is odd), added to its chain. So each
    family covers the hole by itself, the caps' corners are crossings and the zero (points of the
    surface), and the strips that fork there meet at the zero.

    Parameters
    ----------
    raw : list
        Chains as :func:`_assemble` takes them; their quads are ``P[C[cells]]`` (h: corners in cell
        order, v: rotated by one).
    C : (c, 4) int
        All cells (point ids); ``kind == 0`` marks the closed ones (the others are cut by a boundary).
    P : (p, 3) float
    zeros : (z, 3) float

    Returns
    -------
    raw : list
        The chains with their caps.
    capped : int
        Holes closed: loops around a zero whose every side is the end of a strip.
    """
    if len(zeros) == 0 or len(C) == 0:
        return raw, 0
    loops = _open_loops(C[kind == 0])
    rot = {"h": [0, 1, 2, 3], "v": [1, 2, 3, 0]}
    owner = {}  # frozenset rung -> (chain, at_end, bottom id, top id)
    for r, (fam, idx, Q3, quad_cell, cells, mid, starts, closed) in enumerate(raw):
        if closed or len(cells) == 0:
            continue
        first = C[cells[0]][rot[fam]]
        last = C[cells[-1]][rot[fam]]
        owner[frozenset((int(first[0]), int(first[3])))] = (r, False, int(first[0]), int(first[3]))
        owner[frozenset((int(last[1]), int(last[2])))] = (r, True, int(last[1]), int(last[2]))
    caps = {}  # chain -> {"start": quad, "end": quad}
    done = 0
    for loop in loops:
        k = len(loop)
        centre = P[loop].mean(axis=0)
        dz = np.linalg.norm(zeros - centre, axis=1)
        z = int(np.argmin(dz))
        side_len = float(np.mean(np.linalg.norm(P[loop] - P[np.roll(loop, -1)], axis=1)))
        reach = float(np.linalg.norm(P[loop] - zeros[z], axis=1).max())
        if dz[z] > 2 * side_len or reach > 4 * side_len or not 4 <= k <= 16:
            continue  # not a fork's hole (a boundary, or a hole around a hole of the surface)
        sides = [owner.get(frozenset((loop[i], loop[(i + 1) % k]))) for i in range(k)]
        if any(x is None for x in sides):
            continue
        fams = [raw[x[0]][0] for x in sides]
        if len(set(fams)) < 2:
            continue
        Z = zeros[z]
        for i, (r, at_end, bottom, top) in enumerate(sides):
            # The fan triangles this strip takes: its own, then those of the other family's sides
            # that follow it around the loop (up to the next side of its own family).
            run = 0
            while fams[(i + 1 + run) % k] != fams[i]:
                run += 1
            X = [P[loop[(i + 2 + j) % k]] for j in range(run)]
            if at_end:
                a_id, b_id = bottom, top
            else:  # built as the end of the chain turned half round, then turned back
                a_id, b_id = top, bottom
            forward = b_id == loop[(i + 1) % k]  # the fan goes on past the rung's top corner
            A, B = P[a_id], P[b_id]
            quads = []
            if forward:
                quads.append([A, Z, X[0] if X else Z, B])
                quads += [[Z, Z, X[j + 1], X[j]] for j in range(run - 1)]
            else:
                quads.append([A, X[0] if X else Z, Z, B])
                quads += [[X[j], X[j + 1], Z, Z] for j in range(run - 1)]
            quads = np.asarray(quads, float)
            d02 = np.full(len(quads), not forward)
            if not at_end:
                quads = quads[::-1][:, [2, 3, 0, 1]]
                d02 = d02[::-1]
            caps.setdefault(r, {})["end" if at_end else "start"] = (quads, d02)
        done += 1
    if not caps:
        return raw, 0
    out = []
    for r, item in enumerate(raw):
        if r not in caps:
            out.append(item + (None,))
            continue
        fam, idx, Q3, quad_cell, cells, mid, starts, closed = item
        c = caps[r]
        folds = np.full(len(Q3), -1, np.int8)  # -1: choose the fold; 0/1: the cap's fold
        if "start" in c:
            q, d = c["start"]
            Q3 = np.concatenate([q, Q3])
            quad_cell = np.concatenate([np.repeat(quad_cell[:1], len(q)), quad_cell])
            mid, starts = mid + len(q), starts + len(q)
            folds = np.concatenate([d.astype(np.int8), folds])
        if "end" in c:
            q, d = c["end"]
            Q3 = np.concatenate([Q3, q])
            quad_cell = np.concatenate([quad_cell, np.repeat(quad_cell[-1:], len(q))])
            folds = np.concatenate([folds, d.astype(np.int8)])
        out.append((fam, idx, Q3, quad_cell, cells, mid, starts, closed, folds))
    return out, done


def _round_axis(a, b, ratio: float = 0.1):
    """Round periods in cell units; a period within ``ratio`` of an axis is put on it.

    A period of ``(18.2, 0.8)`` cells rounded to ``(18, 1)`` makes the leaves along it spiral
    through every strip before closing (one endless strip); ``(18, 0)`` closes them after one turn,
    for a correction of 0.8 cells spread over 18.
    """
    ra, rb = np.round(a), np.round(b)
    ra = np.where(np.abs(a) < ratio * np.abs(b), 0.0, ra)
    rb = np.where(np.abs(b) < ratio * np.abs(a), 0.0, rb)
    return ra, rb


def _even_spacing(periods, h, spread: float = 0.1, steps: int = 41):
    """Spacings near ``h`` at which every period spans an even number of cells (a+b even).

    A plain weave colours cell ``(i, j)`` by the parity of ``i + j``; it closes around every loop
    of the surface exactly when each period moves ``i + j`` by an even number. Among spacings within
    ``spread`` of ``h`` in each direction, take the one with the fewest odd periods, then the
    smallest rounding of the periods, then the nearest to ``h``.

    Returns
    -------
    h_s, h_t : float
    odd : int
        Periods still odd (0 unless no spacing in the range makes them all even).
    """
    f = np.linspace(1 - spread, 1 + spread, steps)
    hs = h * f[:, None, None]
    ht = h * f[None, :, None]
    a = periods.real[None, None] / hs
    b = periods.imag[None, None] / ht
    ra, rb = _round_axis(a, b)
    odd = (np.mod(ra + rb, 2) != 0).sum(axis=2)
    err = np.maximum(np.abs(a - ra), np.abs(b - rb)).max(axis=2)
    near = np.abs(np.log(f))[:, None] + np.abs(np.log(f))[None, :]
    score = odd * 100.0 + err + 0.1 * near
    i, j = np.unravel_index(np.argmin(score), score.shape)
    return float(h * f[i]), float(h * f[j]), int(odd[i, j])


def _euler_of(cmap):
    from .topology import mesh_topology
    return int(mesh_topology(cmap.V, cmap.F)["euler"])


def _next_by_side(C, out_side, in_side):
    """The cell across each cell's ``out_side`` (a pair of corner slots), -1 where there is none:
    the cell whose ``in_side`` is the same two points."""
    P = int(C.max()) + 1
    key_in = C[:, in_side[0]] * P + C[:, in_side[1]]
    key_out = C[:, out_side[0]] * P + C[:, out_side[1]]
    order = np.argsort(key_in)
    pos = np.clip(np.searchsorted(key_in[order], key_out), 0, len(C) - 1)
    found = key_in[order][pos] == key_out
    return np.where(found, order[pos], -1)


def _chains(nxt):
    """Split a successor array (-1: none; injective) into chains and cycles of indices."""
    n = len(nxt)
    has_prev = np.zeros(n, bool)
    has_prev[nxt[nxt >= 0]] = True
    seen = np.zeros(n, bool)
    chains, closed = [], []
    for start in np.nonzero(~has_prev)[0]:
        c = [start]
        seen[start] = True
        k = nxt[start]
        while k >= 0 and not seen[k]:
            c.append(k)
            seen[k] = True
            k = nxt[k]
        chains.append(np.asarray(c))
        closed.append(False)
    for start in np.nonzero(~seen)[0]:
        if seen[start]:
            continue
        c = [start]
        seen[start] = True
        k = nxt[start]
        while not seen[k]:
            c.append(k)
            seen[k] = True
            k = nxt[k]
        chains.append(np.asarray(c))
        closed.append(True)
    return chains, closed


def _boundary_loops(F):
    """Boundary half-edges ``u -> w`` (the surface on their left) as loops: ``(next, pos, loops)``
    with ``next[u] = w``, ``pos[u] = (loop, index of u in it)``."""
    a = F.ravel()
    b = np.roll(F, -1, axis=1).ravel()
    n = int(F.max()) + 1
    code, rev = a * n + b, b * n + a
    srt = np.sort(code)
    pos_ = np.clip(np.searchsorted(srt, rev), 0, len(srt) - 1)
    once = srt[pos_] != rev
    nxt = dict(zip(a[once].tolist(), b[once].tolist()))
    pos, loops = {}, []
    for start in nxt:
        if start in pos:
            continue
        loop, x = [], start
        while x in nxt and x not in pos:
            pos[x] = (len(loops), len(loop))
            loop.append(x)
            x = nxt[x]
        loops.append(loop)
    return nxt, pos, loops


def _boundary_fills(C, kind, P, base, bedge, V, F, zeros):
    """Polygons closing each boundary cell up to the boundary curve itself.

    A boundary cell has two crossings and two points where cut lines reach the boundary; the quad
    through them cuts off the boundary between those two points by a chord (a whole corner, where
    the boundary turns). Its polygon follows the mesh boundary instead: ``x1, x2, h2``, the
    boundary vertices from ``h2`` on to ``h1``, ``h1`` (counter-clockwise). Where the next
    boundary point after ``h2`` is not ``h1`` (the chord joins two boundaries across a zero whose
    neighbourhood reaches them), the polygon goes from ``h2`` to the middle of the boundary up to
    the next point, across to the zero and from the middle of the boundary before ``h1``: the cell
    on the other side takes the rest, so the two cover the zero's neighbourhood between them.

    Returns
    -------
    fills : dict
        Cell index -> ``(keys, coords)``: the polygon's vertices as hashable keys (``("p", id)``
        points of ``P``, ``("m", v)`` mesh vertices, ``("z", k)`` zeros) and their positions.
    zero_fills : int
        How many of them go round a zero.
    """
    if len(bedge) == 0 or not np.any(kind > 0):
        return {}, 0
    nxt, pos, loops = _boundary_loops(F)
    used = np.unique(C[kind > 0])
    used = used[used >= base]
    on_edge = {j: tuple(int(x) for x in bedge[j - base]) for j in used.tolist()}
    # Crossings on the boundary (where the boundary is itself a cut line): their cells' sides
    # there are chords of the boundary too.
    eu = np.fromiter(nxt.keys(), np.int64, len(nxt))
    ew = np.fromiter(nxt.values(), np.int64, len(nxt))
    cand = np.unique(C)
    cand = cand[cand < base]
    if len(eu) and len(cand):
        elen = np.linalg.norm(V[ew] - V[eu], axis=1)
        etree = cKDTree(0.5 * (V[eu] + V[ew]))
        d0, _ = etree.query(P[cand])
        cand = cand[d0 <= elen.max()]
        if len(cand):
            _, ei = etree.query(P[cand], k=min(4, len(eu)))
            ei = ei.reshape(len(cand), -1)
            for col in range(ei.shape[1]):
                e = ei[:, col]
                x0, ed = V[eu[e]], V[ew[e]] - V[eu[e]]
                u = np.clip(np.einsum("ij,ij->i", P[cand] - x0, ed) / np.maximum(elen[e] ** 2, 1e-300), 0, 1)
                dd = np.linalg.norm(P[cand] - x0 - u[:, None] * ed, axis=1)
                for j, k in zip(cand[dd <= 1e-7 * elen[e]].tolist(), e[dd <= 1e-7 * elen[e]].tolist()):
                    on_edge.setdefault(j, (int(eu[k]), int(ew[k])))
    where = {}
    for j, (u, w) in on_edge.items():
        if nxt.get(u) != w:
            if nxt.get(w) != u:
                continue
            u, w = w, u
        L = float(np.linalg.norm(V[w] - V[u]))
        t = float(np.linalg.norm(P[j] - V[u])) / max(L, 1e-300)
        lp, i = pos[u]
        where[j] = (lp, i, t)
    order = sorted(where, key=lambda j: where[j])
    nxt_hit, prv_hit = {}, {}
    by_loop = {}
    for j in order:
        by_loop.setdefault(where[j][0], []).append(j)
    for hs in by_loop.values():
        for i, j in enumerate(hs):
            nxt_hit[j] = hs[(i + 1) % len(hs)]
            prv_hit[j] = hs[i - 1]

    def arc(j, k):  # mesh boundary vertices strictly between hits j and k, going forward
        lp, ij, tj = where[j]
        _, ik, tk = where[k]
        loop = loops[lp]
        n = len(loop)
        cnt = (ik - ij) % n
        if cnt == 0 and tk <= tj:
            cnt = n
        return [loop[(ij + 1 + r) % n] for r in range(cnt)]

    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    ftree = cKDTree(V[F].mean(axis=1))
    surface = qc.MeshDistance(V, F)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    fills, n_zero = {}, 0
    for c in range(len(C)):
        ids = C[c].tolist()
        if kind[c] > 0:
            cross = [i < base for i in ids]
            r = next((r for r in range(4) if cross[r] and cross[(r + 1) % 4]
                      and not cross[(r + 2) % 4] and not cross[(r + 3) % 4]), None)
        else:  # a closed cell with a side on the boundary
            r = next((r for r in range(4) if ids[(r + 2) % 4] in where and ids[(r + 3) % 4] in where
                      and nxt_hit[ids[(r + 2) % 4]] == ids[(r + 3) % 4]), None)
        if r is None:
            continue
        x1, x2, h2, h1 = (ids[(r + i) % 4] for i in range(4))
        if h1 not in where or h2 not in where:
            continue
        chord = float(np.linalg.norm(P[h2] - P[h1]))
        keys = [("p", x1), ("p", x2), ("p", h2)]
        if nxt_hit[h2] == h1:
            a = arc(h2, h1)
            if not a:
                continue  # the chord is the boundary
            keys += [("m", v) for v in a]
            pts = np.concatenate([P[[h2]], V[a], P[[h1]]])
            if np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() > 2.5 * max(chord, 1e-300):
                continue  # not the boundary between them (the arc runs round the surface)
        elif len(zeros) and kind[c] > 0 and prv_hit[h1] != h2:
            mid = 0.5 * (P[h1] + P[h2])
            dz = np.linalg.norm(zeros - mid, axis=1)
            z = int(np.argmin(dz))
            a1, a2 = arc(h2, nxt_hit[h2]), arc(prv_hit[h1], h1)
            if dz[z] > chord or not a1 or not a2:
                continue
            keys += [("m", v) for v in a1[:len(a1) // 2 + 1]] + [("z", z)]
            keys += [("m", v) for v in a2[len(a2) // 2:]]
        else:
            continue
        keys.append(("p", h1))
        X = np.asarray([P[k] if t == "p" else (V[k] if t == "m" else zeros[k]) for t, k in keys])
        # The fan from x1 (or else from x2) must turn one way on the surface (no triangle folded
        # over another).
        for keys_, X_ in ((keys, X), (keys[1:] + keys[:1], np.roll(X, -1, axis=0))):
            A, B = X_[1:-1], X_[2:]
            tn = np.cross(A - X_[0], B - X_[0])
            ref = fn[ftree.query((X_[0] + A + B) / 3)[1]]
            ok = (np.einsum("ij,ij->i", tn, ref) > 0) & (np.linalg.norm(tn, axis=1) > 1e-9 * chord * chord)
            if ok.all():
                # Not farther from the surface than the quad it replaces (a fan across a curved
                # cell spans more of the curve than the quad's fold triangles), or than 0.5% of
                # the diagonal.
                Q = P[[x1, x2, h2, h1]][None]
                T = qc.quad_triangles(Q, qc.fold_diagonal(Q))[0]
                old = surface(np.concatenate([T.mean(axis=1), 0.5 * (Q[0] + np.roll(Q[0], -1, axis=0))])).max()
                new = surface(np.concatenate([(X_[0] + A + B) / 3, 0.5 * (X_[0] + X_[1:])])).max()
                if new <= max(old, 5e-3 * diag):
                    fills[c] = (keys_, X_, {("p", x1), ("p", x2)})
                break
        else:
            continue
        n_zero += any(t == "z" for t, _ in keys)
    return fills, int(n_zero)


def _fill_chain(quad_keys, keys, X, mark_side):
    """The quads of a strip through a filled boundary cell: the fan of its polygon ``keys`` from
    ``keys[0]``, entered by the same rung as the cell's quad and left by the same (or, where the
    strip ends at the boundary, by a boundary edge). ``quad_keys``: the keys of the cell's quad
    corners in the strip's order. Returns ``(quads (k, 4, 3), index of the quad holding the
    triangle with the side mark_side)`` or None where the strip does not run through the cell so."""
    tris = [(keys[0], keys[t + 1], keys[t + 2]) for t in range(len(keys) - 2)]
    last = len(tris) - 1
    pos = {k: X[i] for i, k in enumerate(keys)}
    k0, k1, k2, k3 = quad_keys

    def find(side):
        return [i for i, t in enumerate(tris) if side <= set(t)]

    ie, ix = find({k0, k3}), find({k1, k2})
    rev = False
    exit_ = (k1, k2)
    if ie and ie[0] in (0, last):
        seq = tris if ie[0] == 0 else tris[::-1]
        if not ix:
            exit_ = None  # the strip ends at the boundary here
        elif ix[-1 if ie[0] == 0 else 0] != (last if ie[0] == 0 else 0):
            return None
    elif ix and not ie and ix[0] in (0, last):  # the strip starts at the boundary here
        seq = tris if ix[0] == 0 else tris[::-1]
        rev, exit_ = True, None
        k0, k3 = k2, k1
    else:
        return None
    mark_tri = tris[find(mark_side)[0]] if find(mark_side) else tris[0]
    bottom, top = k0, k3
    quads, mark = [], 0
    for i, tri in enumerate(seq):
        third = [k for k in tri if k not in (bottom, top)]
        if len(third) != 1 or bottom not in tri or top not in tri:
            return None
        w = third[0]
        nxt = set(seq[i + 1]) if i + 1 < len(seq) else (set(exit_) if exit_ is not None else {bottom, w})
        if tri == mark_tri:
            mark = len(quads)
        if bottom in nxt and w in nxt:
            quads.append([bottom, bottom, w, top])
            top = w
        elif top in nxt and w in nxt:
            quads.append([bottom, w, top, top])
            bottom = w
        else:
            return None
    if exit_ is not None and (bottom, top) != exit_:
        return None
    Q = np.asarray([[pos[k] for k in q] for q in quads], float)
    # Each quad is a triangle with two equal corners: fold it so that the other half is the empty
    # one (0 == 1 along 0-2, 2 == 3 along 1-3), as the fork caps do.
    d02 = np.asarray([q[0] == q[1] for q in quads], np.int8)
    if rev:
        Q = Q[::-1][:, [2, 3, 0, 1]]
        d02 = 1 - d02[::-1]
        mark = len(Q) - 1 - mark
    return Q, mark, d02


def _fill_boundary(raw, C, fills):
    """Replace every filled boundary cell's quad in the chains by the fan of its polygon."""
    if not fills:
        return raw, 0
    rot = {"h": [0, 1, 2, 3], "v": [1, 2, 3, 0]}
    out, n = [], 0
    for item in raw:
        fam, idx, Q3, quad_cell, cells, mid, starts, closed = item[:8]
        folds = item[8] if len(item) > 8 and item[8] is not None else np.full(len(Q3), -1, np.int8)
        hit = [i for i, c in enumerate(cells.tolist()) if c in fills]
        if not hit:
            out.append(item)
            continue
        ends = np.append(starts[1:], len(Q3))
        parts_q, parts_c, parts_f = [], [], []
        new_mid, new_starts = mid.copy(), starts.copy()
        at = 0
        prev = 0
        for i in range(len(cells)):
            a, b = int(starts[i]), int(ends[i])
            seg = None
            if cells[i] in fills and b - a == 1:
                keys, X, side = fills[cells[i]]
                qk = [("p", int(x)) for x in C[cells[i]][rot[fam]]]
                seg = _fill_chain(qk, keys, X, side) if i > 0 or starts[0] == 0 else None
            if i == 0:
                a = 0  # quads before the first cell (a cap) stay with it
            if seg is None:
                parts_q.append(Q3[a:b])
                parts_c.append(quad_cell[a:b])
                parts_f.append(folds[a:b])
                new_starts[i] = at + (int(starts[i]) - a)
                new_mid[i] = at + (int(mid[i]) - a)
                at += b - a
            else:
                q, mk, d02 = seg
                parts_q.append(q)
                parts_c.append(np.full(len(q), cells[i]))
                parts_f.append(d02)
                new_starts[i] = at
                new_mid[i] = at + mk
                at += len(q)
                n += 1
        Q3n = np.concatenate(parts_q)
        out.append((fam, idx, Q3n, np.concatenate(parts_c), cells, new_mid, new_starts, closed,
                    np.concatenate(parts_f)))
    return out, n
