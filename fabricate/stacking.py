"""Stack nesting: long curved strips laid on top of each other like the rows of a woven mat.

Strips of one family are neighbours on the surface, so their flattened outlines are nearly
parallel curves: laid one above the other, each at the spacing from the one below, they waste
little. This is a skyline packer on exact geometry:

1. The sheet keeps a *skyline*: for every 1 mm column across the sheet, the top of everything
   placed there, grown by the spacing.
2. Each part is tried in a handful of rotations (its long axis along either side of the sheet,
   flipped by 180 degrees or not, small tilts of both, never mirrored: a strip has a printed
   side). For each rotation its *lower profile* (the bottom of the part per column) is dropped
   onto the skyline at every column offset at once (numpy): where it comes to rest, and how much
   the skyline rises (the part's own columns plus the area trapped under it: the waste).
3. The few candidates with the least waste are dropped exactly (a translational ray cast between
   the polygons, :func:`fabricate.nesting._compact`, down and then left) and checked with shapely
   (inside the margin, at least the spacing from every other part). The one that raises the
   skyline least wins; a part goes on the first sheet where one fits, else on a new sheet.
4. Parts are taken in the given order (the strips file keeps each family's neighbours together),
   so each strip lands on the one beside it on the surface, whose edge has the same shape.
"""
from __future__ import annotations

import math
import time

import numpy as np
import shapely
from numpy.lib.stride_tricks import sliding_window_view
from shapely.geometry import Polygon

from geometry.errors import InputError

from .nesting import (Nesting, Placement, _as_polygon, _compact, _dims, _exact_ok, _fits_no_sheet,
                      _hull_angles_fitting, _min_rect_angle, _placing_sequence, _ring_edges, _rotate,
                      _sheet_frame)

_COL = 1.0                 # skyline column width, mm
_TILTS = (0.0, 2.0, -2.0, 4.0, -4.0, 7.0, -7.0)   # degrees off the long axis
_QUARTERS = (0.0, 180.0, 90.0, 270.0)   # the long axis along x (either way) or along y
_EXACT_TRIES = 4           # best candidates per part and sheet dropped exactly


class _StackSheet:
    def __init__(self, index, W, H, margin):
        self.index = index
        self.x0 = margin
        self.ncol = int(math.floor((W - 2 * margin) / _COL))
        self.sky = np.full(self.ncol, margin - 1e9)   # nothing placed: no obstacle but the margin
        self.polys = []
        self.grown_edges = []
        self.area = 0.0
        self.top = 0.0

    def edges(self):
        return np.concatenate(self.grown_edges) if self.grown_edges else np.zeros((0, 4))

    def add(self, poly, spacing):
        self.polys.append(poly)
        grown = poly.buffer(spacing + 0.02, quad_segs=8) if spacing > 0 else poly
        self.grown_edges.append(_ring_edges(grown))
        _, hi = _profiles(grown, self.x0, self.ncol)
        ok = np.isfinite(hi)
        self.sky[ok] = np.maximum(self.sky[ok], hi[ok])
        self.area += poly.area
        self.top = max(self.top, poly.bounds[3])


def _boundary_points(poly, step=0.25):
    polys = [poly] if poly.geom_type == "Polygon" else list(poly.geoms)
    pts = []
    for p in polys:
        ring = shapely.segmentize(p.exterior, step)
        pts.append(np.asarray(ring.coords))
    return np.concatenate(pts)


def _profiles(poly, x0, ncol):
    """Lowest and highest y of ``poly`` in each column ``[x0 + k, x0 + k + 1)`` (inf where empty).

    From the boundary sampled every 0.25 mm: off by at most the rise of the outline over a quarter
    millimetre, which the exact drop that follows corrects.
    """
    P = _boundary_points(poly)
    k = np.floor((P[:, 0] - x0) / _COL).astype(np.int64)
    keep = (k >= 0) & (k < ncol)
    lo = np.full(ncol, np.inf)
    hi = np.full(ncol, -np.inf)
    np.minimum.at(lo, k[keep], P[keep, 1])
    np.maximum.at(hi, k[keep], P[keep, 1])
    return lo, hi


class _Shape:
    """One rotation of a part, moved so that its bounding box starts at (0, 0)."""

    def __init__(self, P, angle):
        R = _rotate(P, angle)
        self.shift = -R.min(0)
        self.R = R + self.shift
        self.angle = angle
        self.poly = Polygon(self.R)
        self.width, self.height = self.R.max(0)
        n = int(math.ceil(self.width / _COL)) + 1
        lo, hi = _profiles(self.poly, 0.0, n)
        # a column the boundary samples missed (a very steep side) rests on its neighbours
        if not np.isfinite(lo).all():
            idx = np.flatnonzero(np.isfinite(lo))
            lo = np.interp(np.arange(n), idx, lo[idx])
            hi = np.interp(np.arange(n), idx, hi[idx])
        self.low, self.high = lo, hi


def _drop_all(sheet: _StackSheet, shape: _Shape, margin, H):
    """For every column offset: rest height ``ty``, skyline rise (mm^2) and whether it fits."""
    n = len(shape.low)
    if n > sheet.ncol:
        return None
    win = sliding_window_view(sheet.sky, n)              # (offsets, n)
    rest = np.max(win - shape.low[None, :], axis=1)      # lift so that no column is below
    ty = np.maximum(rest, margin)
    # what the skyline rises by: the part's own columns plus the area trapped under it
    rise = (ty[:, None] + shape.high[None, :]) - np.maximum(win, margin)
    waste = np.clip(rise, 0.0, None).sum(axis=1) * _COL
    fits = ty + shape.height <= H - margin + 1e-9
    return ty, waste, fits


def _angles(poly, inner, rotation_step_deg):
    hull = np.asarray(poly.convex_hull.exterior.coords)
    if rotation_step_deg:
        angles = np.arange(0.0, 360.0, float(rotation_step_deg))
    else:
        base = _min_rect_angle(poly)
        angles = np.array([base + q + t for q in _QUARTERS for t in _TILTS])
    angles = np.mod(angles, 360.0)
    slack = _hull_angles_fitting(hull, inner, angles)
    return [float(a) for a, s in zip(angles, slack) if s >= -1e-9]


def _skyline_candidates(sheet, shapes, margin, H):
    """Where the profiles say each rotation rests on the skyline: per rotation its two least
    wasteful column offsets (the lower top breaks ties), best first, as ``(key, shape index,
    translation)``; the translation starts a little above the rest, the exact drop closes the gap."""
    out = []
    for m, sh in enumerate(shapes):
        res = _drop_all(sheet, sh, margin, H)
        if res is None:
            continue
        ty, waste, fits = res
        if not fits.any():
            continue
        idx = np.flatnonzero(fits)
        key = waste[idx] + 1e-3 * (ty[idx] + sh.height)
        for q in np.argsort(key)[:2]:
            j = int(idx[q])
            t = np.array([sheet.x0 + j * _COL + 1e-3, min(ty[j] + 0.6, H - margin - sh.height)])
            out.append((float(key[q]), m, t))
    out.sort(key=lambda c: c[0])
    return out


def _rise(sheet, shape, t, margin):
    """Skyline rise (mm^2) of ``shape`` at translation ``t`` (shape frame)."""
    n = len(shape.low)
    k0 = min(max(int(math.floor((t[0] - sheet.x0) / _COL)), 0), max(sheet.ncol - n, 0))
    sky = sheet.sky[k0:k0 + n]
    rise = (t[1] + shape.high[:len(sky)]) - np.maximum(sky, margin)
    return float(np.clip(rise, 0.0, None).sum() * _COL)


def _place(sheet, shapes, margin, spacing, W, H):
    """Best placement of one part on ``sheet``: (shape, translation, polygon) or None."""
    edges = sheet.edges()
    best, exact = None, 0
    for _, m, t in _skyline_candidates(sheet, shapes, margin, H):
        sh = shapes[m]
        if exact >= _EXACT_TRIES:
            break
        if not _exact_ok(Polygon(sh.R + t), sheet, margin, spacing, W, H):
            continue
        if len(edges):
            t = _compact(sh.R, t, edges, margin, spacing)
        final = Polygon(sh.R + t)
        if not _exact_ok(final, sheet, margin, spacing, W, H):
            continue
        exact += 1
        # the skyline's rise again, now at the exact position
        score = (_rise(sheet, sh, t, margin), float(t[1] + sh.height))
        if best is None or score < best[0]:
            best = (score, sh, t, final)
    return None if best is None else best[1:]


def nest_stacked(outlines, *, sheet=(600.0, 400.0), margin=5.0, spacing=3.0,
                 rotation_step_deg=None, order="given", progress=None) -> Nesting:
    """Place closed outlines on sheets by stacking them on a skyline (see the module docstring).

    Parameters are those of :func:`fabricate.nesting.nest_outlines` (``order`` "given" or "area").

    Returns
    -------
    Nesting
        Check it with :func:`fabricate.nesting.check_nesting` as any other (layout does).

    Raises
    ------
    InputError
        If a part fits no empty sheet in any allowed rotation.
    """
    t_start = time.perf_counter()
    W, H, margin, spacing, inner = _sheet_frame(sheet, margin, spacing)
    polys = [_as_polygon(o, f"outline {i}") for i, o in enumerate(outlines)]
    seq = _placing_sequence(polys, order)
    sheets: list[_StackSheet] = []
    placements = {}
    for done, i in enumerate(seq):
        poly = polys[i]
        P = np.asarray(shapely.geometry.polygon.orient(poly, 1.0).exterior.coords)[:-1]
        angles = _angles(poly, inner, rotation_step_deg)
        if not angles:
            raise _fits_no_sheet(i, poly, W, H, margin)
        shapes = [_Shape(P, a) for a in angles]
        placed = None
        for sh in sheets:
            if sh.area + poly.area > inner[0] * inner[1]:
                continue
            placed = _place(sh, shapes, margin, spacing, W, H)
            if placed:
                break
        if placed is None:
            sh = _StackSheet(len(sheets), W, H, margin)
            sheets.append(sh)
            placed = _place(sh, shapes, margin, spacing, W, H)
            if placed is None:
                raise InputError(f"part {i} ({_dims(poly)}) could not be stacked on an empty "
                                 f"{W:g} x {H:g} mm sheet",
                                 hint="use a larger sheet or smaller margin")
        shape, t, final = placed
        # the placement maps the part's own coordinates: rotate, then the shape's shift and t
        off = shape.shift + t
        placements[i] = Placement(i, sh.index, shape.angle, (float(off[0]), float(off[1])))
        sh.add(final, spacing)
        if progress:
            progress((done + 1) / len(seq), f"stacked {done + 1} of {len(seq)} parts")
    return Nesting.from_sheets([placements[i] for i in range(len(polys))], sheets, sheet=(W, H),
                               margin=margin, spacing=spacing, t_start=t_start)
