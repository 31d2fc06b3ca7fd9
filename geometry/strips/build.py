"""From a conformal map to two woven families of flattened strips: the whole strips pipeline.

``build_strips`` chains the steps: strip frame and cut-line levels (:mod:`geometry.strips.frame`,
:mod:`geometry.strips.levels`, :mod:`geometry.strips.measured_levels`), the crossings and the shared
quads (:mod:`geometry.strips.crossings`), then :func:`geometry.strips.assembly.assemble`: unfolding,
over/under and crossing marks, and the measurements the report gives.
Maps with up to two periods (quad, annulus, punctured sphere, torus) use the period-adapted frame,
where every leaf closes or ends at the boundary and the cut lines are placed for even widths; maps
with more (higher genus, bordered via the double cover) go through :mod:`geometry.strips.genus`:
evenly spaced cut lines with the periods rounded, leaves traced across the cut, strips that fork
at the zeros.
Lengths are in the units of ``cmap.V`` (millimetres once the stage has scaled the model).
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..conformal_result import ConformalMap
from ..errors import InputError
from .assembly import StripSet, assemble
from .crossings import cell_corners, locate_crossings
from .fallbacks import WIDE_FACTOR, guarded_levels
from .flatten_report import cell_strain
from .frame import st_coordinates, strip_frame
from .genus import genus_strips
from .levels import (along_leaf_variation, capped_density, estimated_widths, face_curvature, midpoints,
                     place_levels, refine_levels, sag_density, shape_operator, width_density)
from .measured_levels import sag_levels, strip_sags
from .pinches import ease_pinches
from .creases import CREASE_ANGLE_DEG, crease_levels, sharp_edges, snap_levels, straighten_creases
from .quasiconformal import EVEN_WIDTHS_MAX_ANGLE_DEG, even_area_coordinates
from .widths import (PLAN_MARGIN, SPREAD_TARGET, WIDTH_MARGIN, finer_levels, merged_subdivision,
                     narrowest_beyond_tapers, regroup, strip_lines, width_figures)


# The share of the sag tolerance the rungs get when the cut lines are placed by measured sag: a
# quad's fold triangles also bend along the strip and twist, and on the Kitten they stood 7-10%
# further off the surface than the sag of their rungs.
RUNG_SHARE = 0.85

__all__ = ["build_strips", "strip_counts"]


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
                 min_width: float | None = None, quasi_conformal: float | None = None,
                 even_widths: float | None = SPREAD_TARGET, follow_edges: bool = True,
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
        ``sag`` off it: there the strips are narrower (:func:`geometry.strips.levels.capped_density`; the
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
    min_width : float, optional
        No strip narrower (length units of ``cmap.V``) except at tips: where a strip would be,
        two neighbouring strips end side by side and the strips beside them widen
        (:mod:`geometry.strips.widths`); where one strip alone stays narrower between strips with
        width to give, its cut lines are eased apart there (:mod:`geometry.strips.pinches`); the
        report's ``min_width`` says what was done and what is left. Maps with more than two
        periods (traced leaves) do not regroup: there the cut lines are spaced wider until no
        strip is narrower, and ``placement_notes`` says so.
    even_widths : float or None
        With ``min_width``: regroup the strips for even widths as well, aiming for the 95th
        percentile of a family's rung widths at most this many times the 5th
        (:func:`geometry.strips.widths.even_plan`); a family that cannot get there at the asked
        count gets a cut line halfway between each two, kept where that evens its widths more
        (said in ``placement_notes``). None: regroup only where strips are narrower than
        ``min_width``.
    quasi_conformal : float, optional
        Degrees: reparametrise both strip coordinates for even widths along the leaves, as far as
        the leaves still cross at 90 degrees plus or minus this (:mod:`geometry.strips.quasiconformal`);
        the report's ``quasi_conformal`` gives the blend and the angles. Maps with up to two periods.
        0: conformal. None (default): with ``min_width`` and ``even_widths``, 15 degrees
        (:data:`geometry.strips.quasiconformal.EVEN_WIDTHS_MAX_ANGLE_DEG`, chosen by measurement)
        where a family's width varies along its leaves by more than the square root of
        ``even_widths`` (:func:`geometry.strips.levels.along_leaf_variation`; the report's
        ``quasi_conformal.default`` says), conformal otherwise.
    follow_edges : bool
        With ``equalize``: a part's sharp edges that run along a family's leaves take cut lines
        (:func:`geometry.strips.creases.snap_levels`), and edges that drift across the levels
        are made levels first (:func:`geometry.strips.creases.straighten_creases`, tilting the
        leaves by up to 35 degrees there). With ``min_width``, the straightened strips are kept
        unless they fall further short of the paper's targets (spread, coverage, width, distance,
        marks; :func:`_shortfall`) than the strips without:
        ``report["creases"]["straightened_kept"]`` says which. False: neither.
    progress : callable, optional
        ``progress(fraction, message)``.

    Returns
    -------
    strip_set : StripSet
    """
    kw = dict(width=width, equalize=equalize, sag=sag, tolerance=tolerance, max_sub=max_sub,
              min_width=min_width, quasi_conformal=quasi_conformal, even_widths=even_widths)
    ss = _build_strips(cmap, strips, strips_v, follow_edges=follow_edges, progress=progress, **kw)
    creases = ss.report.get("creases", {})
    if not (min_width and any(isinstance(c, dict) and "straightened" in c for c in creases.values())):
        return ss
    # The edges were made levels by tilting the leaves, which squeezes strips beside them: where
    # that leaves more of the paper's figures off their targets, or more strips too narrow to
    # weave (a thin frame at 3 mm strips), keep them as they were.
    plain = _build_strips(cmap, strips, strips_v, follow_edges="levels", progress=None, **kw)
    narrow = [sum(x.report["min_width"]["narrow_rungs"].values()) for x in (ss, plain)]
    short = [_shortfall(x.report, even_widths) for x in (ss, plain)]
    keep = short[0] <= short[1]
    chosen = ss if keep else plain
    chosen.report.setdefault("creases", {"note": creases.get("note", "")})
    chosen.report["creases"]["straightened_kept"] = bool(keep)
    chosen.report["creases"]["straightened_narrow_rungs"] = {"straightened": int(narrow[0]), "not": int(narrow[1])}
    chosen.report["creases"]["straightened_shortfall"] = {"straightened": short[0], "not": short[1]}
    return chosen


def _shortfall(report, even_widths):
    """How far a strip set falls short of the paper's targets, summed, each in its own scale: a
    family's spread over ``even_widths`` (per unit of it), coverage under 0.97 (per 0.03), rungs
    under the minimum width beyond the tapers (per 0.5% of the rungs), the quads' distance over
    1.5% of the diagonal (per 1.5%) and the marks over 1 mm apart (per mm). 0: all met."""
    mw, widths = report["min_width"], report["rung_widths_mm"]
    narrow = mw.get("narrow_rungs_beyond_tapers", mw["narrow_rungs"])
    short = 0.0
    for f in "hv":
        if f in widths and even_widths is not None:
            short += max(widths[f]["spread"] - even_widths, 0.0) / even_widths
        short += max(0.97 - report["coverage"][f], report["coverage"][f] - 1.03, 0.0) / 0.03
        short += narrow[f] / max(mw["rungs"][f], 1) / 0.005
    short += max(report["distance_to_mesh_mm"]["max_rel_diagonal"] - 0.015, 0.0) / 0.015
    short += max(report.get("marks_apart_mm", {}).get("max", 0.0) - 1.0, 0.0)
    return round(float(short), 3)


def _build_strips(cmap, strips, strips_v, *, width, equalize, sag, tolerance, max_sub, min_width,
                  quasi_conformal, even_widths, follow_edges, progress):
    """:func:`build_strips` with ``follow_edges`` True (snap and straighten), ``"levels"`` (snap
    only) or False."""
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
        ss = genus_strips(cmap, strips, strips_v, width, say, t0)
        if min_width:  # traced leaves do not regroup: fewer, wider strips where they are too narrow
            ss = _genus_min_width(cmap, ss, strips, strips_v, width, float(min_width), say, t0)
            ss.report["min_width"] = _min_width_report(ss.strips, float(min_width), None)
        return ss
    frame = strip_frame(cmap)
    st = st_coordinates(cmap, frame)
    qc_info = None
    qc_why = None
    if quasi_conformal is None:  # part of evening the widths for paper, where the leaves need it
        quasi_conformal = 0.0
        if min_width and even_widths is not None:
            # Where a strip's width varies along it by less than the square root of the target,
            # the cut lines and the regrouping even the rest; there the map stays conformal (a
            # flat annulus: its circles are even, and the quasi-conformal map would tilt them).
            along = along_leaf_variation(V, F, st, frame)
            if max(along.values()) > np.sqrt(even_widths):
                quasi_conformal = EVEN_WIDTHS_MAX_ANGLE_DEG
            qc_why = {"chosen_deg": quasi_conformal, "along_leaf_variation_p90": {f: round(x, 3) for f, x in along.items()},
                      "threshold": round(float(np.sqrt(even_widths)), 3)}
    if quasi_conformal:  # even widths along the leaves, the crossing angle within the bound
        st, qc_info = even_area_coordinates(V, F, st, frame, max_angle=float(quasi_conformal))
    bins = int(np.clip(np.sqrt(len(F)) / 2, 32, 512))
    dens_t = width_density(V, F, st, frame, axis=1, bins=bins)
    dens_s = width_density(V, F, st, frame, axis=0, bins=bins)
    n_h, n_v = strip_counts(frame, dens_t, dens_s, strips, strips_v, width)
    straightened = {}
    sharp = sharp_edges(V, F) if equalize and follow_edges else None
    if equalize and follow_edges is True and len(sharp[0]):  # edges that drift across the levels: made levels
        for fam, axis, n in (("h", 1, n_h), ("v", 0, n_v)):
            moved, info = straighten_creases(V, F, st, frame, axis, n, sharp=sharp)
            if info:
                st, straightened[fam] = moved, info
        if straightened:
            dens_t = width_density(V, F, st, frame, axis=1, bins=bins)
            dens_s = width_density(V, F, st, frame, axis=0, bins=bins)
    levels = {}
    width_spread = {}
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    tol = None if tolerance is None else float(tolerance) * diag
    kappa = face_curvature(V, F) if tol else None
    sag_info = {}
    notes = []  # what was done instead of what was asked, for the report and the console
    crease_info = {}  # per family: sharp edges along its leaves, and the cut lines put on them
    shape = shape_operator(V, F) if equalize == "sag" else None
    def place(fam, n, frame, st, per_strip=12):
        """The family's ``n`` strips' cut lines, what the placement says, and a note when it
        placed them another way than asked (``per_strip``: the measured placement's grid levels
        per strip)."""
        axis, (lo, hi), per, dens = ((1, frame.t_range, frame.periodic_t, dens_t) if fam == "h"
                                     else (0, frame.s_range, frame.periodic_s, dens_s))
        info, note = None, None
        if equalize == "sag":
            edges, rho = sag_density(V, F, st, frame, axis, float(sag) * diag, bins, S=shape)
            d, needed, capped = capped_density(n, edges, dens[1], rho)
            if needed <= n:
                # The estimate is safe and can be met: even widths, narrowed where it says.
                chosen = place_levels(lo, hi, n, per, edges, d)
                info = {"strips_needed": round(needed, 1), "narrowed_fraction": round(capped, 3),
                        "placement": "estimate"}
            else:
                # It cannot: the strips are as wide as the surface is round (a neck, a body on a
                # thin handle), where k w^2 / 8 grows without bound while the true sag of a rung
                # cannot exceed the size of the feature, so the estimate narrows the wrong strips.
                # Place the cut lines by the measured sag of their rungs instead (minimax).
                try:
                    chosen, info = sag_levels(V, F, st, frame, axis, n, RUNG_SHARE * float(sag) * diag, diag, dens,
                                              per_strip=per_strip)
                except InputError as exc:  # the operator asked for strips: place them another way
                    chosen, info = np.full(n + (0 if per else 1), np.nan), {"placement": "measured",
                                                                             "error": str(exc)}
                info["strips_needed_estimated"] = round(needed, 1)
                # A strip much wider than even widths is measured, not refused: wide where the
                # surface is flat (a bust's base) it is sound, within the quads' whole tolerance.
                used = info.get("tolerance_used_rel_diagonal")
                wide = {}

                def check(which, lv=chosen, ax=axis, out=wide):
                    out["which"], out["sag"] = which, strip_sags(V, F, st, frame, ax, lv, which)
                    return out["sag"]

                chosen, note = guarded_levels(chosen, lo, hi, per, n, dens, f"{fam} strips: the measured placement",
                                              sag_check=check, sag_tol=None if used is None else used * diag / RUNG_SHARE)
                if wide:
                    info["wide_strips_measured"] = {
                        "strips": [int(i) for i in wide["which"]],
                        "sag_rel_diagonal": [round(float(x) / diag, 5) for x in wide["sag"]]}
                if note:
                    info["placement"] = "even mean widths"
        elif equalize == "max":
            chosen = place_levels(lo, hi, n, per, *width_density(V, F, st, frame, axis, bins, power=np.inf))
        elif equalize:
            chosen = place_levels(lo, hi, n, per, *dens)
        else:
            chosen = place_levels(lo, hi, n, per)
        if sharp is not None and len(sharp[0]) and np.all(np.isfinite(chosen)):
            # A sharp edge along the leaves takes a cut line: no rung folds over it.
            creases = crease_levels(V, F, st, frame, axis, n, sharp=sharp)
            if len(creases):
                chosen, moved = snap_levels(chosen, creases, lo, hi, per, dens)
                crease_info[fam] = {"creases": int(len(creases)), "lines_on_creases": moved,
                                    **({"straightened": straightened[fam]} if fam in straightened else {})}
        return chosen, info, note

    for fam, n, (lo, hi), per, dens in (("h", n_h, frame.t_range, frame.periodic_t, dens_t),
                                        ("v", n_v, frame.s_range, frame.periodic_s, dens_s)):
        chosen, info, note = place(fam, n, frame, st)
        if info is not None:
            sag_info[fam] = info
        if note:
            notes.append(note)
        wu = estimated_widths(place_levels(lo, hi, n, per), per, hi - lo, *dens)
        wc = estimated_widths(chosen, per, hi - lo, *dens)
        levels[fam] = chosen
        width_spread[fam] = {"conformal_steps": float(wu.max() / max(wu.min(), 1e-300)),
                             "placed": float(wc.max() / max(wc.min(), 1e-300))}
    # The measured placement may put a closed family's first cut line anywhere in its period: move
    # the frame's origin onto it, so the levels start at 0 as the crossings and the refinement expect.
    shift = {fam: float(levels[fam][0] - lo) if per else 0.0
             for fam, (lo, _), per in (("h", frame.t_range, frame.periodic_t), ("v", frame.s_range, frame.periodic_s))}
    if shift["h"] or shift["v"]:
        frame = dataclasses.replace(frame, origin=frame.origin + shift["v"] * frame.e1 + shift["h"] * frame.e2)
        st = st - np.array([shift["v"], shift["h"]])  # the same as the shifted frame's coordinates
        for fam in "hv":
            if shift[fam]:  # only a closed family moves; a bounded one keeps its boundary levels
                levels[fam] = levels[fam] - shift[fam]
                levels[fam][0] = 0.0
    timings["levels"] = time.perf_counter() - t0
    say(0.2, "locating the crossings of the cut lines")
    t1 = time.perf_counter()
    ps, pt = frame.periodic_s, frame.periodic_t
    g = None if min_width else _grids(V, F, st, frame, levels, tol, kappa, max_sub)
    merge_info = None
    asked = {"h": len(levels["h"]) - (0 if pt else 1), "v": len(levels["v"]) - (0 if ps else 1)}
    if min_width:
        # Widened strips keep to the rungs' share of the sag tolerance the placement used.
        used = [sag_info.get(f, {}).get("tolerance_used_rel_diagonal", RUNG_SHARE * sag) for f in "hv"]
        sag_tol = max(used) * diag
        how = {"h": False, "v": False}
        planned_width = float(min_width) * WIDTH_MARGIN  # the rungs cut come out a little narrower
        chosen = _regrouped(V, F, st, frame, levels, tol, kappa, max_sub, how, planned_width, sag_tol, even_widths)
        coarse = chosen[1]
        # A family whose widths cannot be evened at the asked count (a body on a thin handle: wide
        # flat strips where sag allows, narrow ones where the surface is round) gets twice the cut
        # lines: its strips split in two where they would be too wide, and regroup in fours into
        # the asked ones elsewhere. Kept where it evens the widths more.
        finer = {f: even_widths is not None and coarse[f]["spread"] > PLAN_MARGIN * even_widths for f in "hv"}
        if any(finer.values()):
            pick = _finer_strips(place, levels, asked, finer, frame, st, lambda fr, s_, lv, fine: _regrouped(
                V, F, s_, fr, lv, tol, kappa, max_sub, fine, planned_width, sag_tol, even_widths),
                float(even_widths))
            if max(pick[4][1][f]["spread"] for f in "hv") < max(coarse[f]["spread"] for f in "hv"):
                how, frame, st, levels, chosen = pick
        g, raw, centre_pts, merge_info = _resubdivided(V, F, st, frame, levels, tol, kappa, max_sub, how,
                                                       planned_width, sag_tol, even_widths, chosen)
        for f in "hv":
            merge_info[f]["refined"] = how[f]
            if how[f]:
                lo_, hi_ = merge_info[f]["side_by_side"]
                what = ("a cut line was added halfway between each two" if how[f] == "halfway" else
                        f"the cut lines were placed for {2 * asked[f]} strips")
                notes.append(f"{f} strips: {asked[f]} asked, but their widths could not be kept within "
                             f"{even_widths:g} times each other at that count: {what} instead, and the "
                             f"strips regroup in fours into {asked[f]} where they are not too wide "
                             f"({lo_} to {hi_} side by side; widths {coarse[f]['spread']:.1f} -> "
                             f"{merge_info[f]['spread']:.1f} times)")
    # With a minimum width the crossings are located for each regrouping tried: one figure for both.
    timings["crossings" if merge_info is None else "crossings_and_regrouping"] = time.perf_counter() - t1
    say(0.4, "unfolding the strips")
    t1 = time.perf_counter()
    cr, C, nv, nh = g.cr, g.C, g.nv, g.nh
    m_h, m_v = g.m_h, g.m_v
    if merge_info is None:
        raw, centre_pts = g.plain_chains(), g.centre_pts
    strain, _ = cell_strain(V, F, st, frame, levels["v"], levels["h"], cr.points[C])
    pieces, colour, conflicts, odd, report = assemble(V, F, raw, centre_pts, nv * nh, say, timings, t1,
                                                      strain=strain, min_width=min_width)
    report["subdivision"] = {"h": [int(x) for x in m_h], "v": [int(x) for x in m_v],
                             "note": "quads per crossing cell along the h (v) strips, per cell column (row)"}
    report.update({
        "h": int(nh), "v": int(nv), "asked": asked,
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
                                  "raised when the count cannot keep the tolerance; wide_strips_measured: "
                                  f"strips more than {WIDE_FACTOR:g} times as wide as even widths, kept only if their "
                                  "measured sag stays within the tolerance)"}} if sag_info else {}),
        "weave": {"conflicts": len(conflicts), "odd_cycles": [raw[i][0] + str(raw[i][1]) for i in odd],
                  "resolution": ("none needed" if not conflicts else
                                 "each odd loop passes over (or under) two crossings in a row at its seam, "
                                 "where it is cut open; both crossings are marked")},
        "snapped_crossings": int(cr.snapped.sum()),
        **({"placement_notes": notes} if notes else {}),
        **({"creases": {**crease_info, "note": "sharp edges of the mesh (faces over "
                        f"{CREASE_ANGLE_DEG:g} degrees apart) running along a family's leaves; "
                        "a cut line was moved onto each, the lines between respaced in proportion"}}
           if crease_info else {}),
        **({"min_width": _min_width_report(pieces, float(min_width), merge_info, even_widths)} if merge_info else {}),
        **({"quasi_conformal": {**(qc_info or {}), **({"default": qc_why} if qc_why else {})}}
           if qc_info or qc_why else {}),
    })
    timings["total"] = time.perf_counter() - t0
    report["timings_s"] = {k: round(v, 4) for k, v in timings.items()}
    say(1.0, "strips ready")
    return StripSet(frame, levels["v"], levels["h"], cr, C, pieces, colour.reshape(nv, nh), report, V, F, st,
                    centre_pts.reshape(nv, nh, 3))


def _narrowest_beyond_tapers(pieces, min_width):
    """The narrowest rung under ``min_width`` outside the tapered tips of any piece, or None."""
    narrow = [w for w in (narrowest_beyond_tapers(s, min_width) for s in pieces) if w is not None]
    return min(narrow) if narrow else None


def _genus_min_width(cmap, ss, strips, strips_v, width, min_width, say, t0, tries: int = 5):
    """Traced strips (genus 2 and more) no narrower than ``min_width`` outside their tips.

    Traced leaves do not regroup, but their widths vary little (the form is chosen for even
    widths): where some are too narrow, the cut lines are spaced wider, in the ratio of the
    narrowest to the minimum (with the planning margin), until none is, and a note says how many
    strips were made instead of the asked.
    """
    narrowest = _narrowest_beyond_tapers(ss.strips, min_width)
    if narrowest is None:
        return ss
    scale, first = 1.0, narrowest
    for _ in range(tries):
        # At most a fifth wider a try: the spacing that closes the weave round the periods jumps
        # (the Fertility's narrowest 2.2 mm at 40 strips and still under 3 at 1.45 times wider), and
        # a sliver far under the minimum is no measure of the rest.
        scale *= min(min_width * WIDTH_MARGIN / narrowest, 1.2)
        ss = genus_strips(cmap, strips, strips_v, width, say, t0, scale=scale)
        narrowest = _narrowest_beyond_tapers(ss.strips, min_width)
        if narrowest is None:
            break
    if strips is not None:
        n_h, n_v = int(strips), int(strips_v if strips_v is not None else strips)
        asked = f"{n_h} + {n_v} strips"
        instead = f"about {max(round(n_h / scale), 1)} + {max(round(n_v / scale), 1)} strips' spacing"
    else:
        asked, instead = f"strips {float(width):g} mm wide", f"strips about {float(width) * scale:.3g} mm wide"
    note = (f"{asked} would be {first:.2f} mm at the narrowest, under the {min_width:g} mm minimum width: "
            f"the cut lines are spaced {scale:.2f} times wider instead ({instead}; traced strips, on a surface "
            f"of genus 2 and more, do not regroup)")
    if narrowest is not None:
        note += f"; still {narrowest:.2f} mm at the narrowest"
    ss.report["placement_notes"] = ss.report.get("placement_notes", []) + [note]
    return ss


def _min_width_report(pieces, min_width, info, even_widths=None):
    """What the minimum width (and the even widths) did: junctions per family, the widths as cut
    (p5, p95 and their ratio, on the flattened strips, tips apart), the rungs still narrower."""
    fig = width_figures(pieces, min_width)  # an open strip's end rungs are its tips: left out
    narrow = {f: fig[f]["narrow"] if f in fig else 0 for f in "hv"}
    beyond = {f: fig[f]["narrow_beyond_tapers"] if f in fig else 0 for f in "hv"}
    rungs = {f: fig[f]["rungs"] if f in fig else 0 for f in "hv"}
    if info is None:
        info = {"h": {"junctions": 0}, "v": {"junctions": 0}, "merged_cells": 0,
                "applied": "no: the strips of a surface of genus 2 and more (traced leaves) do not regroup; "
                           "where they would be narrower, their cut lines are spaced wider (placement_notes)"}
    fams = {f: {**info[f], **({"p5_mm": round(fig[f]["p5"], 3), "p95_mm": round(fig[f]["p95"], 3),
                               "spread": round(fig[f]["spread"], 3)} if f in fig else {})} for f in "hv"}
    return {"min_width_mm": min_width, "even_widths": even_widths, **fams, "merged_cells": info["merged_cells"],
            "applied": info.get("applied", "yes"), "narrow_rungs": narrow,
            "narrow_rungs_beyond_tapers": beyond, "rungs": rungs,
            "note": "junctions: places where two neighbouring strips end side by side and the strips beside "
                    "them widen (or, read the other way, two strips begin between two that narrow); spread: "
                    "p95 / p5 of the family's rung widths as cut, aimed at even_widths or less; refined: the "
                    "family's cut lines were doubled ('halfway' lines or 'placed' for twice the strips) where "
                    "the asked count could not be evened; narrow_rungs: inner rungs still narrower than "
                    "min_width (where a widened strip is still narrow, or no group of four could take the strip); "
                    "narrow_rungs_beyond_tapers: of those, the ones not in a tapered tip (from an open strip's "
                    "end inward, its rungs widening up to min_width); pinched_lines_eased: cut lines moved "
                    "apart along the rungs, tapering over a few rungs, where one strip alone was narrower "
                    "between strips that could give it the width"}


def _subdivision(Qc, max_sub, max_len=None, aspect=(1.5, 1.5)):
    """Quads per crossing cell along the h strips (per column) and the v strips (per row).

    A cell much longer than wide is cut so its quads are at most about ``aspect`` (h, v) times as
    long as wide (1.5; 3 for a family with twice the asked cut lines, whose strips are mostly
    regrouped two into one again), and (with ``max_len : (n_v, n_h)``) at most
    ``max_len`` long, where the surface bends: short quads follow the surface and the leaf's
    length closely.
    """
    s_sides = np.stack([np.linalg.norm(Qc[..., 1, :] - Qc[..., 0, :], axis=-1),
                        np.linalg.norm(Qc[..., 2, :] - Qc[..., 3, :], axis=-1)])
    t_sides = np.stack([np.linalg.norm(Qc[..., 3, :] - Qc[..., 0, :], axis=-1),
                        np.linalg.norm(Qc[..., 2, :] - Qc[..., 1, :], axis=-1)])
    along_s, along_t = s_sides.mean(axis=0), t_sides.mean(axis=0)
    # A strip's width in a cell is its wider rung: a cell that tapers to a point (at a pole, where
    # all the strips of a family meet) is a tip, not a cell ever longer than wide.
    with np.errstate(divide="ignore", invalid="ignore"):
        need_h = np.nan_to_num(along_s / t_sides.max(axis=0), nan=1.0, posinf=float(max_sub) * 1.5) / aspect[0]
        need_v = np.nan_to_num(along_t / s_sides.max(axis=0), nan=1.0, posinf=float(max_sub) * 1.5) / aspect[1]
    if max_len is not None:
        need_h = np.maximum(need_h, along_s / max_len)
        need_v = np.maximum(need_v, along_t / max_len)
    m_h = np.clip(np.ceil(need_h.max(axis=1)), 1, max_sub).astype(np.int64)
    m_v = np.clip(np.ceil(need_v.max(axis=0)), 1, max_sub).astype(np.int64)
    return m_h, m_v


def _regrouped(V, F, st, frame, levels, tol, kappa, max_sub, finer, min_width, sag_tol, target):
    """The grids of ``levels`` and their regrouping, planned only: ``(grids, info)`` (the chains
    come with :func:`_resubdivided`, for the plan chosen)."""
    g = _grids(V, F, st, frame, levels, tol, kappa, max_sub, (finer["h"], finer["v"]))
    *_, info = regroup(*g.regroup_args, min_width, sag_tol, target=target, finer=(finer["h"], finer["v"]),
                       chains=False)
    return g, info


def _resubdivided(V, F, st, frame, levels, tol, kappa, max_sub, finer, min_width, sag_tol, target, planned):
    """:func:`_regrouped`'s result with the quads cut again as long as the regrouped strips are
    wide, not the cells they were planned on (:func:`geometry.strips.widths.merged_subdivision`)."""
    g, info = planned
    m = merged_subdivision(g.cr.points[g.cr.pid], *info["plan"][:2], g.ps, g.pt, g.need_len_h, g.need_len_v,
                           max_sub)
    if not (np.array_equal(m[0], g.m_h) and np.array_equal(m[1], g.m_v)):
        g = _grids(V, F, st, frame, levels, tol, kappa, max_sub, (finer["h"], finer["v"]), m=m, like=g)
    g, eased = _eased(V, F, st, frame, levels, g, info["plan"], min_width)
    raw, centre_pts, _, info = regroup(*g.regroup_args, min_width, sag_tol, target=target, plan=info["plan"])
    for f in "hv":
        info[f]["pinched_lines_eased"] = eased["lines"][f]
    return g, raw, centre_pts, info


def _eased(V, F, st, frame, levels, g, plan, target):
    """The grids ``g`` with the strips the plan leaves pinched under ``target`` eased apart
    (:func:`geometry.strips.pinches.ease_pinches`), and what moved."""
    gh, gv = plan[:2]
    bounds = (strip_lines(gh, g.nh, np.repeat(np.arange(g.nv), g.m_h), g.ps, g.pt),
              strip_lines(gv, g.nv, np.repeat(np.arange(g.nh), g.m_v), g.pt, g.ps))
    grid_h, grid_v, info = ease_pinches(V, F, st, frame, levels, g.sub_s, g.sub_t, g.off_s, g.off_t, g.grid_h,
                                        g.grid_v, bounds, target)
    return dataclasses.replace(g, grid_h=grid_h, grid_v=grid_v), info


def _finer_strips(place, levels, asked, finer, frame, st, run, target):
    """Twice the cut lines for the families in ``finer``, the way that evens their widths most.

    Two ways: the family's placement asked for twice the strips (on the Kitten's h strips it
    narrows the body's strips where the halfway lines only halve them), or a line halfway between
    each two (:func:`geometry.strips.widths.finer_levels`; on the Kitten's v strips the sag
    placement at 48 narrows the round parts to 1.5 mm, and the halfway lines do better). Each try
    is regrouped (``run(frame, st, levels, finer) -> (grids, info)``, :func:`_regrouped`): the
    placement first, and where a family's spread is over ``target`` with it or its plan leaves cells
    under the minimum width, that family's halfway lines with the other family as it was; the try
    whose families are less over the ``target`` spread in all, then with fewer cells too narrow,
    then the lesser spread is kept.

    Returns
    -------
    pick : tuple
        ``(how {"h", "v": False, "halfway" or "placed"}, frame, st, levels, run's result)``.
    """
    closed = {"h": frame.periodic_t, "v": frame.periodic_s}
    ways = {"halfway": ({f: finer_levels(levels[f], closed[f]) if finer[f] else levels[f] for f in "hv"},
                        {"h": 0.0, "v": 0.0})}

    def moved(shift):
        """The frame and coordinates with closed families' origins moved by ``shift``."""
        fr = dataclasses.replace(frame, origin=frame.origin + shift["v"] * frame.e1 + shift["h"] * frame.e2)
        return fr, st - np.array([shift["v"], shift["h"]])

    placed, shift = dict(levels), {"h": 0.0, "v": 0.0}
    for f in "hv":
        if not finer[f]:
            continue
        chosen, _, note = place(f, 2 * asked[f], frame, st, per_strip=6)  # the asked count's grid
        if note:  # the placement could not take twice the strips: only the halfway lines
            placed = None
            break
        if closed[f]:  # a closed family's first line at 0, as the crossings expect
            shift[f] = float(chosen[0])
            chosen = chosen - shift[f]
            chosen[0] = 0.0
        placed[f] = chosen
    if placed is not None:
        ways["placed"] = (placed, shift)

    def tried(how):
        lv = {f: ways[how[f]][0][f] if how[f] else levels[f] for f in "hv"}
        sh = {f: ways[how[f]][1][f] if how[f] else 0.0 for f in "hv"}
        fr, st2 = moved(sh)
        return how, fr, st2, lv, run(fr, st2, lv, how)

    def still_narrow(t, f):  # cells the plan leaves under the minimum width
        return t[4][1]["plan"][2 if f == "h" else 3]["still_narrow"]

    def score(t):  # how far the families are over the target, then cells left too narrow, the worst spread
        info = t[4][1]
        over = sum(max(info[f]["spread"] - target, 0.0) for f in "hv")
        return (round(over, 3), sum(still_narrow(t, f) for f in "hv"), max(info[f]["spread"] for f in "hv"))

    # The placement first: on most shapes it is enough. Where it leaves a family uneven, or cells
    # too narrow, that family takes the halfway lines instead (the other keeps its placement);
    # the better of the two is kept. On the Kitten the v family's halfway lines leave 7 cells
    # under 3 mm where its placement left 11 (its rungs under 3 mm 34 -> 15, spread 2.47 -> 2.34).
    first = tried({f: finer[f] and ("placed" if "placed" in ways else "halfway") for f in "hv"})
    bad = [f for f in "hv" if finer[f] and (first[4][1][f]["spread"] > target or still_narrow(first, f))]
    if "placed" not in ways or not bad:
        return first
    second = tried({f: "halfway" if f in bad else first[0][f] for f in "hv"})
    return second if score(second) < score(first) else first


@dataclasses.dataclass
class _Grids:
    """The crossings of a set of cut lines, their refined levels and the two families' grids."""
    cr: object
    C: np.ndarray
    m_h: np.ndarray
    m_v: np.ndarray
    off_s: np.ndarray
    off_t: np.ndarray
    sub_s: np.ndarray  # the refined levels along the h strips (off_s[j]: v cut line j's)
    sub_t: np.ndarray  # and along the v strips
    grid_h: object
    grid_v: object
    ps: bool
    pt: bool
    need_len_h: np.ndarray  # quads per column (row) the surface's bending asks for, whatever the width
    need_len_v: np.ndarray
    centres: object  # the cells' conformal centres (Crossings)
    dens: tuple  # the width densities along s and t the sub-quads are spaced by

    @property
    def centre_pts(self):
        """The surface point of every cell's conformal centre, cell order ``j * nh + k``."""
        return self.centres.points[self.centres.pid].reshape(-1, 3)

    @property
    def nv(self):
        return self.C.shape[0]

    @property
    def nh(self):
        return self.C.shape[1]

    @property
    def regroup_args(self):
        return (self.grid_h, self.grid_v, self.off_s, self.off_t, self.m_h, self.m_v, self.centre_pts, self.nv,
                self.nh, self.ps, self.pt)

    def plain_chains(self):
        """Every strip one chain of quads, as the cut lines make them (no regrouping)."""
        nv, nh, m_h, m_v = self.nv, self.nh, self.m_h, self.m_v
        Ch = cell_corners(self.grid_h.pid, self.ps, self.pt)  # (sum m_h, nh, 4)
        Cv = cell_corners(self.grid_v.pid, self.ps, self.pt)  # (nv, sum m_v, 4)
        parent_s = np.repeat(np.arange(nv), m_h)
        parent_t = np.repeat(np.arange(nh), m_v)
        mid_s = self.off_s[:nv] + m_h // 2  # the quad holding (or starting at) each cell's centre
        mid_t = self.off_t[:nh] + m_v // 2
        raw = [("h", k, self.grid_h.points[Ch[:, k]], parent_s * nh + k, np.arange(nv) * nh + k, mid_s,
                self.off_s[:nv], self.ps) for k in range(nh)]
        raw += [("v", j, self.grid_v.points[Cv[j][:, [1, 2, 3, 0]]], j * nh + parent_t, j * nh + np.arange(nh),
                 mid_t, self.off_t[:nh], self.pt) for j in range(nv)]
        return raw


def _grids(V, F, st, frame, levels, tol, kappa, max_sub, finer=(False, False), m=None, like=None):
    """Locate the crossings of ``levels`` (``{"h": (K,), "v": (J,)}``), cut the cells into quads
    along the strips and locate both families' grids (:class:`_Grids`); ``finer`` (h, v): the
    family has twice the asked cut lines; ``m``: the quads per column
    and row, if already known (:func:`geometry.strips.widths.merged_subdivision`); ``like``: the
    grids of the same lines with other quads, whose crossings and densities are kept."""
    ps, pt = frame.periodic_s, frame.periodic_t
    if like is not None:
        cr, C, centres, dens = like.cr, like.C, like.centres, like.dens
    else:
        cr = locate_crossings(V, F, st, frame, levels["v"], levels["h"])
        C = cell_corners(cr.pid, ps, pt)
        centres = locate_crossings(V, F, st, frame, midpoints(levels["v"], ps), midpoints(levels["h"], pt))
        bins = int(np.clip(np.sqrt(len(F)) / 2, 32, 512))
        dens = (width_density(V, F, st, frame, axis=0, bins=bins), width_density(V, F, st, frame, axis=1, bins=bins))
    if tol:
        k_cell = np.maximum(kappa[cr.face[C]].max(axis=-1), kappa[centres.face[centres.pid]])
        max_len = np.sqrt(8 * tol / np.maximum(k_cell, 1e-300))
    else:
        max_len = None
    need_len = _subdivision(cr.points[C], max_sub, max_len, (np.inf, np.inf))  # the bending's share alone
    m_h, m_v = m if m is not None else _subdivision(cr.points[C], max_sub, max_len,
                                                     tuple(3.0 if f else 1.5 for f in finer))
    # Sub-quads even in length along the strips (not in the conformal coordinate).
    sub_s, off_s = refine_levels(levels["v"], m_h, ps, *dens[0])
    sub_t, off_t = refine_levels(levels["h"], m_v, pt, *dens[1])
    # The h strips' quads end on the h cut lines at refined s; the v strips' on the v cut lines at
    # refined t. The refined levels hold the crossing levels bit for bit, so both grids locate the
    # very same crossing points: the corners the two families share.
    grid_h = locate_crossings(V, F, st, frame, sub_s, levels["h"])
    grid_v = locate_crossings(V, F, st, frame, levels["v"], sub_t)
    return _Grids(cr, C, m_h, m_v, off_s, off_t, sub_s, sub_t, grid_h, grid_v, ps, pt, *need_len, centres, dens)
