"""Strips of a map with more than two periods (genus >= 2, or bordered through the double cover).

The leaves are traced across the cut (:mod:`geometry.strips.tracing`) on evenly spaced cut lines; the
chains of cells along each family are the strips, which end where the leaves fork at the zeros of
the form. The hole around each zero is closed by the forking strips' caps (:mod:`geometry.strips.forks`)
and boundary cells follow the boundary curve (:mod:`geometry.strips.boundary_fill`).
"""
from __future__ import annotations

import time

import numpy as np

from ..errors import InputError
from .assembly import StripSet, assemble
from .boundary_fill import boundary_fills, fill_boundary
from .crossings import Crossings
from .forks import cap_forks
from .frame import StripFrame
from .levels import face_areas
from .tracing import genus_grid, independent_periods, round_axis

__all__ = ["genus_strips"]


def genus_strips(cmap, strips, strips_v, width, say, t0, scale: float = 1.0):
    """Strips of a map with more than two periods (genus >= 2): traced leaves, branching at zeros.

    See :mod:`geometry.strips.tracing`. Cut lines are evenly spaced (the same spacing in both
    directions); the numbers of strips follow from it. Uneven spacing cannot close around the
    incommensurate periods, so the widths are evened by the map's choice of form instead
    (:mod:`geometry.form_choice`); ``width_spread`` reports it.

    Parameters
    ----------
    cmap : ConformalMap
    strips, strips_v, width
        As for :func:`geometry.strips.build.build_strips`.
    say : callable
        ``say(fraction, message)``, progress.
    t0 : float
        ``time.perf_counter()`` when the build started (for the report's timings).
    scale : float
        The cut lines' spacing times this (above 1: fewer, wider strips than asked).

    Returns
    -------
    strip_set : StripSet
    """
    timings = {}
    V = np.asarray(cmap.V, float)
    F = np.asarray(cmap.F, np.int64)
    uv = cmap.uv
    z = uv.reshape(-1)
    area_c = 0.5 * np.abs(((uv[:, 1] - uv[:, 0]).conjugate() * (uv[:, 2] - uv[:, 0])).imag).sum()
    area_p = float(face_areas(V, F).sum())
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
    h *= float(scale)
    if area_c / (h * h) > 250_000:
        raise InputError("so many strips make more crossings than anyone can weave",
                         hint="use fewer strips or a larger --width")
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
    raw, capped = cap_forks(raw, C, g["kind"], P, zeros)
    fills, zero_fills = boundary_fills(C, g["kind"], P, int(g["crossings"]), g["boundary_edge"], V, F, zeros)
    raw, _ = fill_boundary(raw, C, fills)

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
    pieces, colour, conflicts, odd, report = assemble(V, F, raw, centre_pts, len(C), say, timings, t1, ends,
                                                       init)
    frame = StripFrame(0j, complex(h_s), 1j * h_t, False, False, (0.0, 0.0), (0.0, 0.0))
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
    cr = Crossings(P, np.arange(len(P))[:, None], np.full(len(P), -1), np.zeros((len(P), 3)),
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
    ra, rb = round_axis(a, b)
    odd = (np.mod(ra + rb, 2) != 0).sum(axis=2)
    err = np.maximum(np.abs(a - ra), np.abs(b - rb)).max(axis=2)
    near = np.abs(np.log(f))[:, None] + np.abs(np.log(f))[None, :]
    score = odd * 100.0 + err + 0.1 * near
    i, j = np.unravel_index(np.argmin(score), score.shape)
    return float(h * f[i]), float(h * f[j]), int(odd[i, j])


def _euler_of(cmap):
    from ..topology import mesh_topology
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
