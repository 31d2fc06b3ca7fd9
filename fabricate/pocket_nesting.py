"""Pocket nesting: the skyline stack, plus filling the pockets that curved strips leave under it.

The stack nesting (:mod:`fabricate.stacking`) only ever drops a part onto the skyline, so the room
trapped under a hook- or lens-shaped strip is lost for good. Here every open sheet keeps both
views of what is placed on it:

- the *skyline* (top of everything per 1 mm column, grown by the spacing), onto which a part is
  dropped at every column offset at once, as in the stack nesting;
- a conservative *raster* of the parts grown by the spacing, correlated with the part's raster
  (``cv2.matchTemplate``, as in :func:`fabricate.nesting.nest_outlines`): its lowest free spots
  lie in the pockets below the skyline whenever the part fits into one.

Candidates of both kinds are slid into contact exactly (:func:`fabricate.nesting._compact`) and
checked with shapely (inside the margin, at least the spacing from every other part). They are
ranked by how much they raise the skyline (the part's own columns above it plus the area trapped
under it): a part that fits into a pocket raises it by nothing, so pockets are filled before the
stack grows and before a new sheet is opened. Parts go on the first open sheet where one fits.

Parts are never mirrored (a strip has a printed side). :func:`nest_pockets` runs a few placing
orders (the widest parts first, the file's order, which keeps neighbours on the surface together,
and, with an ``rng``, seeded shuffles of the file's order in blocks) and keeps the nesting with the
fewest sheets, then the shortest band used on the last one; that band is then shortened further
(:func:`_shorten_last`): the last sheet's parts go into room left on the earlier sheets, and the
rest is laid out again on a sheet cut lower, by bisection, while everything still fits.
"""
from __future__ import annotations

import math
import time

import cv2
import numpy as np
import shapely
from shapely.geometry import Polygon

from geometry.errors import InputError

from .nesting import (Nesting, Placement, _as_polygon, _compact, _dims, _dims_of, _exact_ok,
                      _fits_no_sheet, _make_kernels, _min_rect_angle, _raster_polygon,
                      _raster_resolution, _sheet_frame)
from .stacking import _COL, _Shape, _StackSheet, _angles, _rise, _skyline_candidates

_SKY_TRIES = 3      # skyline candidates per part and sheet dropped exactly
_POCKET_TRIES = 3   # raster (pocket) candidates per part and sheet slid exactly
_POCKET_RISE = 0.05  # a raster spot counts as a pocket when it raises the skyline by this much
                     # of the part's area at most
_POCKET_TILTS = (0.0, 4.0)   # degrees off the long axis (either way) searched for pockets
_POCKET_ROOM = 0.9   # pockets are searched when the free room under the skyline is this much
                     # of the part's area or more


class _PocketSheet(_StackSheet):
    """One sheet: the stack's polygons, grown edges and skyline, plus the raster of the parts."""

    def __init__(self, index, W, H, margin, spacing, res):
        super().__init__(index, W, H, margin)
        self.g0 = np.array([margin - spacing, margin - spacing])
        grid = (int(math.floor((H - 2 * margin + 2 * spacing) / res)),
                int(math.floor((W - 2 * margin + 2 * spacing) / res)))
        self.raster = np.zeros(grid, np.float32)
        self.res = res
        self.half_grown = 0.0  # area of the parts grown by half the spacing (they never overlap)
        self.failed = []      # (length, width) of parts that found no room here
        self.margin = margin

    def copy(self):
        other = _PocketSheet.__new__(_PocketSheet)
        other.__dict__.update(self.__dict__)
        for name in ("sky", "raster"):
            setattr(other, name, getattr(self, name).copy())
        for name in ("polys", "grown_edges", "failed"):
            setattr(other, name, list(getattr(self, name)))
        return other

    def add(self, poly, spacing):
        super().add(poly, spacing)
        r = _raster_polygon(poly, self.g0, self.res, self.raster.shape)
        np.maximum(self.raster, r.astype(np.float32), out=self.raster)
        self.half_grown += poly.buffer(spacing / 2, quad_segs=4).area if spacing > 0 else poly.area

    def room_below(self) -> float:
        """Free area under the skyline (mm^2), an overestimate: where a pocket could be."""
        under = float(np.clip(self.sky - self.margin, 0.0, None).sum() * _COL)
        return under - self.half_grown


class _Part:
    """One part in every allowed rotation: skyline shapes and raster kernels of the same angles."""

    def __init__(self, poly, angles, spacing, res, pocket_tilts=None):
        self.poly = poly
        self.P = np.asarray(shapely.geometry.polygon.orient(poly, 1.0).exterior.coords)[:-1]
        self.shapes = [_Shape(self.P, a) for a in angles]
        # kernels rotate the same ring about the same origin as the shapes (before their shift)
        self.kernels = _make_kernels(Polygon(self.P), angles, spacing, res)
        self.dims = _dims_of(poly)
        # the pocket search (the costly part) runs on fewer rotations: off the long axis by one
        # of _POCKET_TILTS; with fixed rotation steps, on all of them
        base = _min_rect_angle(poly)
        off = [abs((a - base + 45.0) % 90.0 - 45.0) for a in angles]
        self.pocket_kernels = [m for m, d in enumerate(off)
                               if pocket_tilts is None or min(abs(d - t) for t in pocket_tilts) < 1e-6]


def _pocket_candidates(sheet, part):
    """Lowest free raster spot per rotation, as a translation in the shape's frame."""
    out = []
    # no pocket can hold a part larger than all the free room under the skyline
    if not sheet.polys or sheet.room_below() < _POCKET_ROOM * part.poly.area:
        return out
    for m in part.pocket_kernels:
        k = part.kernels[m]
        kh, kw = k.image.shape
        if kh > sheet.raster.shape[0] or kw > sheet.raster.shape[1]:
            continue
        r = cv2.matchTemplate(sheet.raster, k.image, cv2.TM_CCORR)
        free = r < 0.5
        rows = np.flatnonzero(free.any(axis=1))
        if not len(rows):
            continue
        row = int(rows[0])
        col = int(np.flatnonzero(free[row])[0])
        t = sheet.g0 + np.array([col * sheet.res, row * sheet.res]) - np.array(k.bbox[:2])
        # into the frame of the skyline shape of the same angle
        t = t - part.shapes[m].shift
        top = float(t[1] + part.shapes[m].height)
        out.append((top, m, t))
    out.sort(key=lambda c: c[0])
    return out


def _place(sheet, part, margin, spacing, W, H):
    """Best placement of ``part`` on ``sheet``: (shape, translation, polygon) or None."""
    edges = sheet.edges()
    best = None
    for cands, limit, pocket in ((_pocket_candidates(sheet, part), _POCKET_TRIES, True),
                                 (_skyline_candidates(sheet, part.shapes, margin, H), _SKY_TRIES, False)):
        tried, seen = 0, set()
        for _, m, t in cands:
            if tried >= limit:
                break
            if pocket and m in seen:
                continue
            sh = part.shapes[m]
            if not _exact_ok(Polygon(sh.R + t), sheet, margin, spacing, W, H):
                continue
            seen.add(m)
            tried += 1
            if len(edges):
                t = _compact(sh.R, t, edges, margin, spacing)
            final = Polygon(sh.R + t)
            if not _exact_ok(final, sheet, margin, spacing, W, H):
                continue
            rise = _rise(sheet, sh, t, margin)
            if pocket and rise > _POCKET_RISE * part.poly.area:
                continue      # not in a pocket: the skyline candidates place it on the stack
            score = (round(rise, 3), float(t[1] + sh.height))
            if best is None or score < best[0]:
                best = (score, sh, t, final)
    return None if best is None else best[1:]


def _nest_once(parts, seq, W, H, margin, spacing, res, place=_place, sheets=None,
               placements=None):
    """First fit of the parts ``seq`` onto ``sheets`` (copies of them; default none), then new
    sheets. Returns (placements, sheets) including the ``placements`` given."""
    sheets = [sh.copy() for sh in sheets or []]
    placements = dict(placements or {})
    inner_area = (W - 2 * margin) * (H - 2 * margin)
    for i in seq:
        part = parts[i]
        placed = None
        for sh in sheets:
            if sh.area + part.poly.area > inner_area:
                continue
            # a sheet where a part no longer and no wider found no room is full for this one too
            if any(part.dims[0] >= f[0] - 1e-9 and part.dims[1] >= f[1] - 1e-9 for f in sh.failed):
                continue
            placed = place(sh, part, margin, spacing, W, H)
            if placed:
                break
            sh.failed.append(part.dims)
        if placed is None:
            sh = _PocketSheet(len(sheets), W, H, margin, spacing, res)
            sheets.append(sh)
            placed = place(sh, part, margin, spacing, W, H)
            if placed is None:
                raise InputError(f"part {i} ({_dims(part.poly)}) could not be placed on an empty "
                                 f"{W:g} x {H:g} mm sheet", hint="use a larger sheet or smaller margin")
        shape, t, final = placed
        off = shape.shift + t
        placements[i] = Placement(i, sh.index, shape.angle, (float(off[0]), float(off[1])))
        sh.add(final, spacing)
    return placements, sheets


def _key(sheets, W, H, margin):
    """Fewest sheets, then the least material (full sheets plus the last one's used band)."""
    return (len(sheets), round(min(H, sheets[-1].top + margin), 3))


def placing_orders(polys, *, rng=None, shuffles=0, block=4) -> list:
    """The placing orders :func:`nest_pockets` tries: the widest first (the width of the minimum
    rectangle: the most curved strips, hooks and crescents, go down first and the slim ones fill
    in around them and into their pockets), the given order (neighbours on the surface together),
    and with ``rng`` (a numpy Generator) ``shuffles`` orders that keep the given order's blocks
    of ``block`` parts but shuffle the blocks."""
    n = len(polys)
    given = list(range(n))
    widest = sorted(given, key=lambda i: (-_dims_of(polys[i])[1], i))
    orders = [widest, given]
    if rng is not None:
        blocks = [given[k:k + block] for k in range(0, n, block)]
        for _ in range(shuffles):
            perm = rng.permutation(len(blocks))
            orders.append([i for b in perm for i in blocks[b]])
    out, seen = [], set()
    for o in orders:
        if tuple(o) not in seen:
            seen.add(tuple(o))
            out.append(o)
    return out


def nest_pockets(outlines, *, sheet=(600.0, 400.0), margin=5.0, spacing=3.0,
                 rotation_step_deg=None, resolution_mm=None, orders=None, rng=None, shuffles=0,
                 time_budget_s=None, shorten_last=True, progress=None) -> Nesting:
    """Place closed outlines on sheets: skyline stacking with pocket filling (module docstring).

    Parameters
    ----------
    outlines, sheet, margin, spacing, rotation_step_deg, resolution_mm
        As for :func:`fabricate.nesting.nest_outlines`.
    orders : list of list of int, optional
        Placing orders to try (each a permutation of the parts). Default: :func:`placing_orders`.
    rng : numpy.random.Generator, optional
        With ``shuffles``: that many seeded block shuffles of the given order are tried as well.
        The only source of randomness.
    time_budget_s : float, optional
        Stop trying further orders once this much time has passed (the first order always runs).
    progress : callable, optional
        ``progress(fraction, message)``.

    Returns
    -------
    Nesting
        The best over the orders: fewest sheets, then the shortest used band of the last sheet.

    Raises
    ------
    InputError
        If a part fits no empty sheet in any allowed rotation.
    """
    t_start = time.perf_counter()
    W, H, margin, spacing, inner = _sheet_frame(sheet, margin, spacing)
    res = _raster_resolution(W, H, resolution_mm)
    polys = [_as_polygon(o, f"outline {i}") for i, o in enumerate(outlines)]
    parts = []
    for i, poly in enumerate(polys):
        angles = _angles(poly, inner, rotation_step_deg)
        if not angles:
            raise _fits_no_sheet(i, poly, W, H, margin)
        parts.append(_Part(poly, angles, spacing, res,
                           None if rotation_step_deg else _POCKET_TILTS))
    if orders is None:
        orders = placing_orders(polys, rng=rng, shuffles=shuffles)
    place = _place
    best = None
    for k, seq in enumerate(orders):
        if sorted(seq) != list(range(len(polys))):
            raise ValueError("every placing order must be a permutation of the parts")
        if k and time_budget_s is not None and time.perf_counter() - t_start > time_budget_s:
            break
        placements, sheets = _nest_once(parts, seq, W, H, margin, spacing, res, place)
        key = _key(sheets, W, H, margin) if sheets else (0, 0.0)
        if best is None or key < best[0]:
            best = (key, placements, sheets)
        if progress:
            progress((k + 1) / len(orders), f"pocket nesting: order {k + 1} of {len(orders)}")
    _, placements, sheets = best
    if sheets and shorten_last:
        placements, sheets = _shorten_last(parts, placements, sheets, W, H, margin, spacing, res,
                                           place)
    return Nesting.from_sheets([placements[i] for i in range(len(polys))], sheets, sheet=(W, H),
                               margin=margin, spacing=spacing, t_start=t_start)


# --------------------------------------------------------------------------------------------------
# the last sheet's band
# --------------------------------------------------------------------------------------------------
def _fill_sheet(parts, seq, index, W, H, margin, spacing, res, place):
    """As many of the parts ``seq`` as fit on one new sheet (in that order): (sheet, placements)."""
    sh = _PocketSheet(index, W, H, margin, spacing, res)
    inner_area = (W - 2 * margin) * (H - 2 * margin)
    placed = {}
    for i in seq:
        part = parts[i]
        if sh.area + part.poly.area > inner_area:
            continue
        if any(part.dims[0] >= f[0] - 1e-9 and part.dims[1] >= f[1] - 1e-9 for f in sh.failed):
            continue
        got = place(sh, part, margin, spacing, W, H)
        if got is None:
            sh.failed.append(part.dims)
            continue
        shape, t, final = got
        off = shape.shift + t
        placed[i] = Placement(i, index, shape.angle, (float(off[0]), float(off[1])))
        sh.add(final, spacing)
    return sh, placed


def _shorten_last(parts, placements, sheets, W, H, margin, spacing, res, place, tries=3):
    """Shorten the band the last sheet uses: its parts go into room left on the earlier sheets
    where there is any, and the rest is laid out again on a sheet cut lower and lower (bisection
    on the height) while everything still fits. Returns the new (placements, sheets)."""
    last = sheets[-1]
    mine = sorted((i for i, p in placements.items() if p.sheet == last.index),
                  key=lambda i: -parts[i].poly.area)
    placements = dict(placements)
    if len(sheets) > 1:
        keep = []
        for i in mine:
            for sh in sheets[:-1]:
                got = place(sh, parts[i], margin, spacing, W, H)
                if got:
                    shape, t, final = got
                    off = shape.shift + t
                    placements[i] = Placement(i, sh.index, shape.angle, (float(off[0]), float(off[1])))
                    sh.add(final, spacing)
                    break
            else:
                keep.append(i)
        mine = keep
    if not mine:
        return placements, sheets[:-1]
    # the fallback: the parts that stayed, where they were (without those that moved)
    last = _PocketSheet(last.index, W, H, margin, spacing, res)
    for i in mine:
        last.add(Polygon(placements[i].apply(parts[i].P)), spacing)
    best = (last.top + margin, last, {i: placements[i] for i in mine})
    area = sum(parts[i].poly.area for i in mine)
    lo = max(2 * margin + area / (W - 2 * margin), max(parts[i].dims[1] for i in mine) + 2 * margin)
    hi = best[0]
    # longest first, then largest first: the long ones lie along the sheet, the rest fill in
    orders = [sorted(mine, key=lambda i: -parts[i].dims[0]), mine]
    for _ in range(tries):
        if hi - lo < 2.0:
            break
        h = 0.5 * (lo + hi)
        for seq in orders:
            sh, got = _fill_sheet(parts, seq, last.index, W, h, margin, spacing, res, place)
            if len(got) == len(mine):
                best = (sh.top + margin, sh, got)
                hi = min(h, sh.top + margin)
                break
        else:
            lo = h
    _, sh, got = best
    placements.update(got)
    return placements, sheets[:-1] + [sh]
