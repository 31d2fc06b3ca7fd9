"""Nesting: place flattened strips on as few sheets as possible, never overlapping.

The search runs on a raster, the guarantee comes from exact geometry:

1. Each part is tried in a handful of rotations (free rotation: the orientation of its minimum-area
   rectangle, that flipped by 180 degrees, small tilts of both and the two perpendiculars; or only
   multiples of a fixed step). For each rotation the part, grown by the spacing, is rasterised
   *conservatively* (every cell it touches is set) and correlated with the raster of the parts already
   on the sheet (``cv2.matchTemplate``): a zero means no overlap at that offset, and the template's
   valid region keeps the part inside the margin.
2. Per rotation the lowest free offset (then the leftmost) is a candidate; the best few candidates
   slide exactly, down and left in turn, against the other parts grown by the spacing (a
   translational ray cast between polygons), which wins back what the raster cells cost; the one
   whose centre of gravity ends lowest wins ("lowest gravity centre" packing: similar curved
   strips stack inside each other like spoons).
3. Parts go on the first sheet with room (first fit); a sheet where a part no larger found no room
   is skipped.
4. Every final placement is checked with shapely: inside the margin, at least ``spacing`` from every
   other part. A placement that fails the check is never kept.

Strips longer than the sheet are split first (:func:`split_strips`) at a crossing, and both pieces
carry a matching join label.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.ops import split as shapely_split

from geometry.errors import InputError

_EPS = 1e-6
_COMPACT_TRIES = 3   # candidate rotations slid into contact per part and sheet
_TILTS = (0.0, 4.0, -4.0)  # degrees off the part's long axis tried in free rotation


# --------------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Placement:
    """Where one part goes: rotate about the origin by ``angle_deg``, then translate by ``offset``.

    Attributes
    ----------
    index : int
        Index of the part in the list given to :func:`nest_outlines`.
    sheet : int
        0-based sheet number.
    angle_deg : float
        Counter-clockwise rotation about the part's own origin, degrees.
    offset : (2,) float
        Translation after the rotation, millimetres, sheet frame (origin bottom-left, y up).
    """

    index: int
    sheet: int
    angle_deg: float
    offset: tuple[float, float]

    def matrix(self) -> np.ndarray:
        """The 2x3 affine matrix ``[R | t]`` of this placement."""
        a = math.radians(self.angle_deg)
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, self.offset[0]], [s, c, self.offset[1]]])

    def apply(self, points) -> np.ndarray:
        """Map ``points : (n, 2)`` from part coordinates to sheet coordinates."""
        P = np.asarray(points, float).reshape(-1, 2)
        M = self.matrix()
        return P @ M[:, :2].T + M[:, 2]


@dataclass(frozen=True)
class Nesting:
    """The result of :func:`nest_outlines`.

    Attributes
    ----------
    placements : tuple of Placement
        One per input part, in input order.
    sheet : (2,) float
        Sheet (bed) width and height, mm.
    margin, spacing : float
        As given.
    sheet_count : int
    part_area : (sheet_count,) float
        Area of the parts on each sheet, mm^2.
    used_height : (sheet_count,) float
        Top of the highest part on each sheet plus the margin, mm: the sheet above it is left over.
    """

    placements: tuple
    sheet: tuple
    margin: float
    spacing: float
    sheet_count: int
    part_area: tuple
    used_height: tuple
    timings_s: dict = field(default_factory=dict)

    @classmethod
    def from_sheets(cls, placements, sheets: list, *, sheet, margin, spacing, t_start):
        """The result of a nester: ``placements`` in part order, ``sheets`` with ``area`` and ``top``."""
        W, H = sheet
        return cls(
            placements=tuple(placements),
            sheet=(W, H), margin=margin, spacing=spacing, sheet_count=len(sheets),
            part_area=tuple(s.area for s in sheets),
            used_height=tuple(min(H, s.top + margin) for s in sheets),
            timings_s={"nest": time.perf_counter() - t_start},
        )

    def on_sheet(self, sheet: int) -> list:
        """Placements on one sheet (0-based)."""
        return [p for p in self.placements if p.sheet == sheet]

    def utilisation(self) -> dict:
        """Utilisation figures.

        ``per_sheet`` is each sheet's part area over the whole sheet area. ``overall`` is the total
        part area over the material consumed: every sheet but the last in full, and of the last only
        the band up to its highest part (plus the margin), because the rest of it is reusable stock.
        ``full_sheets`` counts every sheet in full.
        """
        W, H = self.sheet
        per = [a / (W * H) for a in self.part_area]
        total = float(sum(self.part_area))
        if not self.sheet_count:
            return {"per_sheet": [], "overall": 0.0, "full_sheets": 0.0}
        consumed = (self.sheet_count - 1) * W * H + W * min(H, self.used_height[-1])
        return {"per_sheet": per, "overall": total / consumed,
                "full_sheets": total / (self.sheet_count * W * H)}


# --------------------------------------------------------------------------------------------------
# geometry helpers
# --------------------------------------------------------------------------------------------------
def _sheet_frame(sheet, margin, spacing):
    """``(W, H, margin, spacing, inner)`` as floats, ``inner`` the room inside the margin; refuses
    a sheet with no room inside its margin and a negative margin or spacing."""
    W, H = float(sheet[0]), float(sheet[1])
    margin, spacing = float(margin), float(spacing)
    if W <= 2 * margin or H <= 2 * margin:
        raise InputError(f"the sheet {W:g} x {H:g} mm has no room inside a {margin:g} mm margin")
    if spacing < 0 or margin < 0:
        raise InputError("margin and spacing must not be negative")
    return W, H, margin, spacing, (W - 2 * margin, H - 2 * margin)


def _raster_resolution(W, H, resolution_mm) -> float:
    """The raster cell in mm: as given, else about 60,000 cells on the sheet (at least 0.5 mm)."""
    return float(resolution_mm) if resolution_mm else max(0.5, math.sqrt(W * H / 6.0e4))


def _placing_sequence(polys, order: str) -> list:
    """Part indices in placing order: ``"given"`` as they come, ``"area"`` the largest first."""
    if order not in ("given", "area"):
        raise ValueError(f"order must be 'given' or 'area', not {order!r}")
    return (list(range(len(polys))) if order == "given"
            else sorted(range(len(polys)), key=lambda i: -polys[i].area))


def _fits_no_sheet(i, poly, W, H, margin) -> InputError:
    return InputError(f"part {i} ({_dims(poly)}) does not fit a {W:g} x {H:g} mm sheet "
                      f"inside a {margin:g} mm margin in any allowed rotation",
                      hint="use a larger sheet, a smaller margin, or split the strip")


def _rotate(P: np.ndarray, angle_deg: float) -> np.ndarray:
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    return P @ np.array([[c, s], [-s, c]])


def _as_polygon(points, what: str = "outline") -> Polygon:
    P = np.asarray(points, float)
    if P.ndim != 2 or P.shape[1] != 2 or len(P) < 3 or not np.isfinite(P).all():
        raise InputError(f"{what} must be a list of at least 3 finite [x, y] points")
    poly = Polygon(P)
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
        if poly.geom_type != "Polygon":
            parts = [g for g in getattr(poly, "geoms", []) if g.geom_type == "Polygon"]
            if not parts:
                raise InputError(f"{what} is not a simple polygon")
            poly = max(parts, key=lambda g: g.area)
    if poly.area <= 0:
        raise InputError(f"{what} has no area")
    return poly


def _hull_angles_fitting(hull: np.ndarray, inner: tuple, angles: np.ndarray) -> np.ndarray:
    """Which rotations (degrees) make the hull's bounding box fit inside ``inner`` = (w, h)."""
    a = np.radians(angles)[:, None]
    x = hull[None, :, 0] * np.cos(a) - hull[None, :, 1] * np.sin(a)
    y = hull[None, :, 0] * np.sin(a) + hull[None, :, 1] * np.cos(a)
    w = x.max(1) - x.min(1)
    h = y.max(1) - y.min(1)
    slack = np.minimum(inner[0] - w, inner[1] - h)
    return slack


def _min_rect_angle(poly: Polygon) -> float:
    """Rotation (degrees) that lays the long side of the minimum-area rectangle along +x."""
    rect = np.asarray(poly.minimum_rotated_rectangle.exterior.coords)[:4]
    e0, e1 = rect[1] - rect[0], rect[2] - rect[1]
    e = e0 if np.hypot(*e0) >= np.hypot(*e1) else e1
    return -math.degrees(math.atan2(e[1], e[0]))


def fits_sheet(outline, *, sheet=(600.0, 400.0), margin=5.0, rotation_step_deg=None,
               diagonal=True, slack=0.0) -> bool:
    """Whether one part fits on an empty sheet inside the margin in some allowed rotation.

    With ``diagonal=False`` only the nesting's usual rotations count (the part's long axis along
    a sheet side, give or take a few degrees): a strip that fits only corner to corner would take
    a sheet to itself, so :func:`split_strips` splits it instead. ``slack`` (mm) asks for that
    much room to spare, so that a piece is easy to place, not only just possible.
    """
    poly = _as_polygon(outline)
    hull = np.asarray(poly.convex_hull.exterior.coords)
    inner = (sheet[0] - 2 * margin, sheet[1] - 2 * margin)
    if diagonal or rotation_step_deg:
        angles = _allowed_angles_for_fit(poly, rotation_step_deg)
    else:
        base = _min_rect_angle(poly)
        angles = np.array([base + t + q for t in _TILTS for q in (0.0, 90.0, 180.0, 270.0)])
    return bool((_hull_angles_fitting(hull, inner, angles) >= slack - 1e-9).any())


def _allowed_angles_for_fit(poly: Polygon, rotation_step_deg):
    if rotation_step_deg:
        return np.arange(0.0, 360.0, float(rotation_step_deg))
    base = _min_rect_angle(poly)
    return np.concatenate([np.arange(0.0, 180.0, 0.5), [base, base + 90.0]])


# --------------------------------------------------------------------------------------------------
# rasters
# --------------------------------------------------------------------------------------------------
def _raster_polygon(poly, origin, res, shape) -> np.ndarray:
    """Raster (uint8 0/1) of ``poly``: the cells it covers or its outline crosses."""
    img = np.zeros(shape, np.uint8)
    polys = [poly] if poly.geom_type == "Polygon" else list(poly.geoms)
    shift = 4  # sub-pixel precision of cv2's fill (1/16 cell)
    for p in polys:
        rings = [np.asarray(p.exterior.coords)] + [np.asarray(r.coords) for r in p.interiors]
        pts = [np.round((r - origin) / res * (1 << shift) - 0.5 * (1 << shift)).astype(np.int32)
               for r in rings]
        cv2.fillPoly(img, pts, 1, lineType=cv2.LINE_8, shift=shift)
        # 4-connected boundary cells: nearly every cell the outline passes through. A cell only
        # grazed at a corner may be missed; the exact check after the raster search catches that.
        cv2.polylines(img, pts, True, 1, thickness=1, lineType=cv2.LINE_4, shift=shift)
    return img


@dataclass
class _Kernel:
    angle: float
    rotated: np.ndarray          # (n, 2) part outline rotated, part frame
    bbox: tuple                  # bbox of the rotated outline grown by the spacing
    image: np.ndarray            # float32 raster of the grown outline
    top: float                   # height of the rotated outline's bbox


@dataclass
class _Sheet:
    index: int
    raster: np.ndarray           # float32, 1 where a part is
    polys: list = field(default_factory=list)      # placed shapely polygons
    grown_edges: list = field(default_factory=list)  # (k, 4) edges of placed polygons grown by spacing
    area: float = 0.0
    top: float = 0.0
    failed: list = field(default_factory=list)    # (length, width) of parts that found no room

    def edges(self) -> np.ndarray:
        return np.concatenate(self.grown_edges) if self.grown_edges else np.zeros((0, 4))


def _ring_edges(poly) -> np.ndarray:
    polys = [poly] if poly.geom_type == "Polygon" else list(poly.geoms)
    out = []
    for p in polys:
        for ring in [p.exterior, *p.interiors]:
            c = np.asarray(ring.coords)
            out.append(np.hstack([c[:-1], c[1:]]))
    return np.concatenate(out)


def _slide_distance(P: np.ndarray, edges: np.ndarray, axis: int) -> float:
    """How far polygon vertices ``P`` can move in direction -axis before touching ``edges``.

    Exact for polygons: contact first happens where a vertex of one meets an edge of the other, so
    vertices of P are cast against the obstacle edges, and obstacle vertices back against P's edges.
    """
    if not len(edges):
        return math.inf
    o = 1 - axis
    Pe = np.hstack([P, np.roll(P, -1, axis=0)])
    # Only P's edges facing the motion (outward normal against it) and their vertices can touch
    # first; the rest of P trails behind them.
    d = Pe[:, 2:] - Pe[:, :2]
    # outward normal of a counter-clockwise ring is (dy, -dx); its component along the axis
    normal_along = -d[:, 0] if axis == 1 else d[:, 1]
    area_sign = np.sign(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))
    facing = (normal_along * area_sign) <= 1e-12
    lead = facing | np.roll(facing, 1)
    Pv = P[lead]
    Pe = Pe[facing]
    best = math.inf
    for verts, segs, sign in ((Pv, edges, 1.0), (edges[:, :2], Pe, -1.0)):
        if not len(verts) or not len(segs):
            continue
        # only (vertex, segment) pairs whose across coordinates can overlap: bucket both
        vi, si = _overlap_pairs(verts[:, o], np.minimum(segs[:, o], segs[:, 2 + o]),
                                np.maximum(segs[:, o], segs[:, 2 + o]))
        if not len(vi):
            continue
        sg = segs[si]
        a1, b1 = sg[:, o], sg[:, 2 + o]          # across coordinate of segment ends
        c1, c2 = sg[:, axis], sg[:, 2 + axis]    # along coordinate of segment ends
        v_o = verts[vi, o]
        v_a = verts[vi, axis]
        lo, hi = np.minimum(a1, b1), np.maximum(a1, b1)
        span = b1 - a1
        inside = (v_o >= lo) & (v_o <= hi) & (np.abs(span) > 1e-12)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (v_o - a1) / span
            along = c1 + t * (c2 - c1)
        # moving P toward -axis: a vertex of P at v_a hits an obstacle at along <= v_a;
        # an obstacle vertex hits an edge of P at along <= ... mirrored.
        gap = (v_a - along) * sign
        gap = np.where(inside & (gap >= -1e-9), gap, np.inf)
        if gap.size:
            best = min(best, float(gap.min()))
    return max(best, 0.0)


def _overlap_pairs(v, lo, hi, bin_mm: float = 4.0):
    """Index pairs (i, j) with ``lo[j] <= v[i] <= hi[j]`` possible: both sides bucketed by bins."""
    b0 = np.floor(lo / bin_mm).astype(np.int64)
    b1 = np.floor(hi / bin_mm).astype(np.int64)
    counts = b1 - b0 + 1
    total = int(counts.sum())
    seg = np.repeat(np.arange(len(lo)), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    bins = np.repeat(b0, counts) + (np.arange(total) - first)
    order = np.argsort(bins, kind="stable")
    bins, seg = bins[order], seg[order]
    vb = np.floor(v / bin_mm).astype(np.int64)
    start = np.searchsorted(bins, vb, "left")
    n = np.searchsorted(bins, vb, "right") - start
    vi = np.repeat(np.arange(len(v)), n)
    offs = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    return vi, seg[np.repeat(start, n) + offs]


# --------------------------------------------------------------------------------------------------
# nesting
# --------------------------------------------------------------------------------------------------
def _candidate_angles(poly: Polygon, rotation_step_deg, inner) -> list:
    hull = np.asarray(poly.convex_hull.exterior.coords)
    if rotation_step_deg:
        angles = np.arange(0.0, 360.0, float(rotation_step_deg))
    else:
        base = _min_rect_angle(poly)
        angles = [base + t for t in _TILTS] + [base + 180.0 + t for t in _TILTS]
        angles += [base + 90.0, base + 270.0]
        # the best-fitting rotation, so that a part that fits only diagonally is still tried
        fine = _allowed_angles_for_fit(poly, None)
        slack = _hull_angles_fitting(hull, inner, fine)
        if slack.max() >= 0 and (_hull_angles_fitting(hull, inner, np.array(angles)) < 0).all():
            a = float(fine[int(np.argmax(slack))])
            angles += [a, a + 180.0]
        angles = np.array(angles)
    angles = np.mod(angles, 360.0)
    slack = _hull_angles_fitting(hull, inner, angles)
    return [float(a) for a, s in zip(angles, slack) if s >= -1e-9]


def _make_kernels(poly: Polygon, angles, spacing, res) -> list:
    out = []
    P = np.asarray(poly.exterior.coords)[:-1]
    for a in angles:
        R = _rotate(P, a)
        rp = Polygon(R)
        grown = rp.buffer(spacing + 0.1 * res, quad_segs=4)
        x0, y0, x1, y1 = grown.bounds
        shape = (int(math.ceil((y1 - y0) / res)) + 1, int(math.ceil((x1 - x0) / res)) + 1)
        img = _raster_polygon(grown, np.array([x0, y0]), res, shape).astype(np.float32)
        out.append(_Kernel(a, R, (x0, y0, x1, y1), img, float(R[:, 1].max() - R[:, 1].min())))
    return out


def nest_outlines(outlines, *, sheet=(600.0, 400.0), margin=5.0, spacing=3.0,
                  rotation_step_deg=None, resolution_mm=None, neighbours=None, order="given",
                  progress=None) -> Nesting:
    """Place closed outlines on as few sheets as possible.

    Parameters
    ----------
    outlines : sequence of (n_i, 2) float
        Closed polygons (first point not repeated), millimetres, any position and orientation.
    sheet : (2,) float
        Sheet width and height, mm.
    margin : float
        Distance every part keeps from the sheet's edges, mm.
    spacing : float
        Smallest distance between two parts, mm.
    rotation_step_deg : float, optional
        Only rotations by multiples of this step (e.g. 90 for grained material). Default: free
        rotation.
    resolution_mm : float, optional
        Raster cell of the search. Default: about 60,000 cells per sheet (2 mm on 600 x 400).
    neighbours : dict, optional
        ``{i: [(j, angle_deg), ...]}``: part ``i`` lies beside part ``j`` on the surface, and turning
        it by ``angle_deg`` relative to ``j`` lines their shared edge up as it was there. Once ``j``
        is placed, ``i`` is also tried at that rotation, so neighbouring strips of one family stack
        inside each other (what a person laying out strips by hand does).
    order : {"given", "area"}
        Place the parts in the order given (keeps neighbours together), or largest first.
    progress : callable, optional
        ``progress(fraction, message)``.

    Returns
    -------
    Nesting

    Raises
    ------
    InputError
        If a part cannot fit on an empty sheet in any allowed rotation.
    """
    t_start = time.perf_counter()
    W, H, margin, spacing, inner = _sheet_frame(sheet, margin, spacing)
    res = _raster_resolution(W, H, resolution_mm)
    # The raster covers the inner area grown by the spacing: a part grown by the spacing then fits
    # the template's valid region exactly when the part itself fits inside the margin.
    g0 = np.array([margin - spacing, margin - spacing])
    grid = (int(math.floor((H - 2 * margin + 2 * spacing) / res)),
            int(math.floor((W - 2 * margin + 2 * spacing) / res)))

    polys = [_as_polygon(o, f"outline {i}") for i, o in enumerate(outlines)]
    order = _placing_sequence(polys, order)
    neighbours = neighbours or {}
    sheets: list[_Sheet] = []
    placements: dict[int, Placement] = {}

    for done, i in enumerate(order):
        poly = polys[i]
        angles = _candidate_angles(poly, rotation_step_deg, inner)
        if not angles:
            raise _fits_no_sheet(i, poly, W, H, margin)
        if not rotation_step_deg:
            hinted = [placements[j].angle_deg + rel for j, rel in neighbours.get(i, [])
                      if j in placements]
            hinted = [a for a in np.mod(hinted, 360.0)
                      if _hull_angles_fitting(np.asarray(poly.convex_hull.exterior.coords),
                                              inner, np.array([a]))[0] >= 0]
            angles = [float(a) for a in hinted] + angles
        kernels = _make_kernels(poly, angles, spacing, res)
        placed = None
        dims = _dims_of(poly)
        for sh in sheets:
            if sh.area + poly.area > inner[0] * inner[1]:
                continue
            # a sheet where a part no longer and no wider found no room is taken to be full for
            # this one too (a shortcut of the search only: every placement is still checked)
            if any(dims[0] >= f[0] - 1e-9 and dims[1] >= f[1] - 1e-9 for f in sh.failed):
                continue
            placed = _place_on(sh, poly, kernels, g0, res, margin, spacing, W, H)
            if placed:
                break
            sh.failed.append(dims)
        if placed is None:
            sh = _Sheet(len(sheets), np.zeros(grid, np.float32))
            sheets.append(sh)
            placed = _place_on(sh, poly, kernels, g0, res, margin, spacing, W, H)
            if placed is None:
                raise InputError(f"part {i} ({_dims(poly)}) could not be placed on an empty "
                                 f"{W:g} x {H:g} mm sheet", hint="use a larger sheet or smaller margin")
        angle, offset, final = placed
        placements[i] = Placement(i, sh.index, angle, (float(offset[0]), float(offset[1])))
        _commit(sh, final, g0, res, spacing)
        if progress:
            progress((done + 1) / len(order), f"placed {done + 1} of {len(order)} parts")

    return Nesting.from_sheets([placements[i] for i in range(len(polys))], sheets, sheet=(W, H),
                               margin=margin, spacing=spacing, t_start=t_start)


def nest_best(outlines, *, orders=("given", "area"), **kw) -> Nesting:
    """:func:`nest_outlines` once per placing order; the nesting with fewest sheets, then the
    highest utilisation, wins (ties: the first order). Keyword arguments go to nest_outlines."""
    best = None
    progress = kw.pop("progress", None)
    for k, order in enumerate(orders):
        each = None if progress is None else (
            lambda f, m, k=k: progress((k + f) / len(orders), f"{m} ({order} order)"))
        n = nest_outlines(outlines, order=order, progress=each, **kw)
        key = (n.sheet_count, -round(n.utilisation()["overall"], 6))
        if best is None or key < best[0]:
            best = (key, n)
    return best[1]


def _dims_of(poly) -> tuple:
    """(length, width) of the minimum-area rectangle."""
    rect = np.asarray(poly.minimum_rotated_rectangle.exterior.coords)[:4]
    a, b = np.hypot(*(rect[1] - rect[0])), np.hypot(*(rect[2] - rect[1]))
    return (float(max(a, b)), float(min(a, b)))


def _dims(poly) -> str:
    rect = np.asarray(poly.minimum_rotated_rectangle.exterior.coords)[:4]
    a, b = np.hypot(*(rect[1] - rect[0])), np.hypot(*(rect[2] - rect[1]))
    return f"{max(a, b):.0f} x {min(a, b):.0f} mm"


def _place_on(sh: _Sheet, poly, kernels, g0, res, margin, spacing, W, H):
    """Best placement of ``poly`` on sheet ``sh``: (angle, offset, shapely polygon) or None."""
    candidates = []
    for k in kernels:
        kh, kw = k.image.shape
        if kh > sh.raster.shape[0] or kw > sh.raster.shape[1]:
            continue
        if sh.polys:
            r = cv2.matchTemplate(sh.raster, k.image, cv2.TM_CCORR)
            free = r < 0.5
        else:
            free = np.ones((sh.raster.shape[0] - kh + 1, sh.raster.shape[1] - kw + 1), bool)
        rows = np.flatnonzero(free.any(axis=1))
        if not len(rows):
            continue
        for row in rows[:3]:  # a few lowest rows: the exact check may still reject one
            cols = np.flatnonzero(free[row])
            col = int(cols[0])
            # translation taking the grown bbox origin to the cell (row, col)
            t = g0 + np.array([col * res, row * res]) - np.array(k.bbox[:2])
            top = float((k.rotated[:, 1] + t[1]).max())
            left = float((k.rotated[:, 0] + t[0]).min())
            candidates.append((top, left, k, t))
    candidates.sort(key=lambda c: (round(c[0], 6), c[1]))
    edges = sh.edges()
    # The raster's lowest free spot per rotation is only a start: each of the best few is slid
    # into contact exactly, and the one whose centre of gravity ends lowest wins.
    best, tried, seen = None, 0, set()
    for top, left, k, t in candidates:
        if tried >= _COMPACT_TRIES:
            break
        if id(k) in seen:
            continue
        P = k.rotated + t
        if not _exact_ok(Polygon(P), sh, margin, spacing, W, H):
            continue
        seen.add(id(k))
        tried += 1
        t = _compact(k.rotated, t, edges, margin, spacing)
        final = Polygon(k.rotated + t)
        if not _exact_ok(final, sh, margin, spacing, W, H):
            continue
        c = final.centroid
        score = (round(c.y, 3), round(c.x, 3))
        if best is None or score < best[0]:
            best = (score, k.angle, t, final)
    if best is None and not sh.polys:
        # An empty sheet and a part that fits only within less than a raster cell (a long strip
        # laid corner to corner): place it exactly at its best-fitting rotation.
        P0 = np.asarray(poly.exterior.coords)[:-1]
        hull = np.asarray(poly.convex_hull.exterior.coords)
        fine = np.concatenate([np.arange(0.0, 360.0, 0.1), [k.angle for k in kernels]])
        slack = _hull_angles_fitting(hull, (W - 2 * margin, H - 2 * margin), fine)
        a = float(fine[int(np.argmax(slack))])
        if slack.max() >= 0:
            R = _rotate(P0, a)
            t = np.array([margin, margin]) - R.min(0) + max(float(slack.max()), 0.0) / 2.0
            final = Polygon(R + t)
            if _exact_ok(final, sh, margin, spacing, W, H):
                return a, t, final
    return None if best is None else best[1:]


def _compact(R: np.ndarray, t: np.ndarray, edges: np.ndarray, margin: float, spacing: float):
    """Slide the placed outline down and left (exact ray casts) while it stays clear."""
    t = t.copy()
    ex0, ex1 = np.minimum(edges[:, 0], edges[:, 2]), np.maximum(edges[:, 0], edges[:, 2])
    ey0, ey1 = np.minimum(edges[:, 1], edges[:, 3]), np.maximum(edges[:, 1], edges[:, 3])
    for _ in range(6):
        moved = 0.0
        for axis in (1, 0):
            P = R + t
            lo, hi = P.min(0), P.max(0)
            # only obstacle edges in the swept band can stop the slide
            if axis == 1:
                keep = (ex1 >= lo[0]) & (ex0 <= hi[0]) & (ey0 <= hi[1])
            else:
                keep = (ey1 >= lo[1]) & (ey0 <= hi[1]) & (ex0 <= hi[0])
            wall = float(lo[axis]) - margin
            d = min(_slide_distance(P, edges[keep], axis), wall) - 1e-4
            if d > 1e-3:
                t[axis] -= d
                moved += d
        if moved < 0.01:
            break
    return t


def _exact_ok(poly: Polygon, sh: _Sheet, margin, spacing, W, H) -> bool:
    x0, y0, x1, y1 = poly.bounds
    if x0 < margin - _EPS or y0 < margin - _EPS or x1 > W - margin + _EPS or y1 > H - margin + _EPS:
        return False
    if not sh.polys:
        return True
    near = [p for p in sh.polys
            if p.bounds[0] < x1 + spacing and p.bounds[2] > x0 - spacing
            and p.bounds[1] < y1 + spacing and p.bounds[3] > y0 - spacing]
    if not near:
        return True
    return bool(shapely.distance(poly, np.array(near, dtype=object)).min() >= spacing - _EPS)


def _commit(sh: _Sheet, poly: Polygon, g0, res, spacing):
    r = _raster_polygon(poly, g0, res, sh.raster.shape)
    np.maximum(sh.raster, r.astype(np.float32), out=sh.raster)
    sh.polys.append(poly)
    # grown a hair beyond the spacing so the chords of the buffer's round corners never cut inside
    grown = poly.buffer(spacing + 0.02, quad_segs=8) if spacing > 0 else poly
    sh.grown_edges.append(_ring_edges(grown))
    sh.area += poly.area
    sh.top = max(sh.top, poly.bounds[3])


# --------------------------------------------------------------------------------------------------
# checking
# --------------------------------------------------------------------------------------------------
def check_nesting(outlines, nesting: Nesting, *, tolerance=1e-6) -> list:
    """Exact check of a nesting; returns a list of problems (empty when all is well).

    Every part placed exactly once, inside the sheet's margin, and at least ``spacing`` from every
    other part on its sheet, measured with shapely on the placed polygons.
    """
    problems = []
    W, H = nesting.sheet
    m, s = nesting.margin, nesting.spacing
    if len(nesting.placements) != len(outlines):
        problems.append(f"{len(outlines)} parts but {len(nesting.placements)} placements")
    seen = sorted(p.index for p in nesting.placements)
    if seen != list(range(len(outlines))):
        problems.append("not every part is placed exactly once")
    by_sheet: dict[int, list] = {}
    for p in nesting.placements:
        poly = Polygon(p.apply(np.asarray(outlines[p.index], float)))
        x0, y0, x1, y1 = poly.bounds
        if x0 < m - tolerance or y0 < m - tolerance or x1 > W - m + tolerance or y1 > H - m + tolerance:
            problems.append(f"part {p.index} leaves the sheet's margin on sheet {p.sheet + 1}")
        by_sheet.setdefault(p.sheet, []).append((p.index, poly))
    for sheet, items in by_sheet.items():
        geoms = np.array([g for _, g in items], dtype=object)
        tree = shapely.STRtree(geoms)
        pairs = tree.query(geoms, predicate="dwithin", distance=s - tolerance)
        for a, b in pairs.T:
            if a < b:
                d = geoms[a].distance(geoms[b])
                problems.append(f"parts {items[a][0]} and {items[b][0]} on sheet {sheet + 1} are "
                                f"{d:.3f} mm apart (spacing {s:g} mm)")
    return problems


# --------------------------------------------------------------------------------------------------
# splitting strips that are longer than the sheet
# --------------------------------------------------------------------------------------------------
def _local_tangent(poly: Polygon, at) -> np.ndarray:
    """Unit vector along the strip at point ``at``.

    The strip is clipped to a disc around ``at`` of 1.5 times its typical width (twice its area
    over its perimeter); the long axis of that piece's minimum rectangle runs along the strip, also
    near an end, where the outline's own corners would mislead a fit to the nearby outline.
    """
    at = np.asarray(at, float)
    width = 2.0 * poly.area / max(poly.length, 1e-12)
    for scale in (1.5, 3.0, 6.0):
        piece = poly.intersection(Point(at).buffer(scale * width, quad_segs=16))
        if piece.is_empty or piece.area <= 0:
            continue
        if piece.geom_type != "Polygon":
            # the disc may catch another arm of a curled strip: keep the piece holding the point
            parts = [g for g in getattr(piece, "geoms", []) if g.geom_type == "Polygon"]
            if not parts:
                continue
            piece = min(parts, key=lambda g: g.distance(Point(at)))
        rect = np.asarray(piece.minimum_rotated_rectangle.exterior.coords)[:4]
        e0, e1 = rect[1] - rect[0], rect[2] - rect[1]
        l0, l1 = np.hypot(*e0), np.hypot(*e1)
        if max(l0, l1) > 1.15 * min(l0, l1):
            e = e0 if l0 >= l1 else e1
            return e / np.linalg.norm(e)
    # no clear direction (a nearly square piece): fall back to the whole outline's long axis
    rect = np.asarray(poly.minimum_rotated_rectangle.exterior.coords)[:4]
    e0, e1 = rect[1] - rect[0], rect[2] - rect[1]
    e = e0 if np.hypot(*e0) >= np.hypot(*e1) else e1
    return e / np.linalg.norm(e)


def cross_section(poly: Polygon, at, tangent=None):
    """The segment across the strip through ``at``, perpendicular to the strip: LineString or None."""
    at = np.asarray(at, float)
    u = _local_tangent(poly, at) if tangent is None else np.asarray(tangent, float)
    n = np.array([-u[1], u[0]])
    reach = math.hypot(*(np.array(poly.bounds[2:]) - poly.bounds[:2]))
    line = LineString([at - n * reach, at + n * reach])
    inter = poly.intersection(line)
    pieces = [g for g in getattr(inter, "geoms", [inter]) if g.geom_type == "LineString" and g.length]
    pt = Point(at)
    pieces = [g for g in pieces if g.distance(pt) < 1e-6]
    return pieces[0] if pieces else None


def _split_at(poly: Polygon, at):
    seg = cross_section(poly, at)
    if seg is None:
        return None
    a, b = np.asarray(seg.coords[0]), np.asarray(seg.coords[-1])
    d = (b - a) / max(np.linalg.norm(b - a), 1e-12)
    cut = LineString([a - d * 0.5, b + d * 0.5])
    parts = [g for g in shapely_split(poly, cut).geoms if g.geom_type == "Polygon"]
    if len(parts) != 2:
        return None
    mid = (a + b) / 2.0
    return parts[0], parts[1], mid, seg


def split_strips(strips, *, sheet=(600.0, 400.0), margin=5.0, rotation_step_deg=None) -> list:
    """Split every strip that does not fit the sheet at crossings, into pieces that do.

    Parameters
    ----------
    strips : list of dict
        Strips as in ``strips.json`` (``id``, ``label``, ``outline2d``, ``crossings`` with ``at2d``,
        ``joins``).
    sheet, margin, rotation_step_deg
        As for :func:`nest_outlines`. A strip is split when it does not fit along a side of the
        sheet (see ``fits_sheet(..., diagonal=False)``).

    Returns
    -------
    pieces : list of dict
        Copies of the strips; a split strip is replaced by its pieces, each with ``id`` and
        ``label`` suffixed ``a``, ``b``, ..., its own ``outline2d`` and ``crossings``, ``piece_of``
        (the strip's id), and in ``joins`` a dict ``{"label": "<label>.J<n>", "at2d": [x, y],
        "across": [[x, y], [x, y]]}`` for each cut, the same on both pieces it separates.

    Raises
    ------
    InputError
        If a strip is too long and has no crossing where a fitting piece could be cut off.
    """
    out = []
    for strip in strips:
        poly = _as_polygon(strip["outline2d"], f"strip {strip.get('id')}: outline2d")
        if fits_sheet(np.asarray(poly.exterior.coords)[:-1], sheet=sheet, margin=margin,
                      rotation_step_deg=rotation_step_deg, diagonal=False):
            out.append(strip)
            continue
        out.extend(_split_one(strip, poly, sheet, margin, rotation_step_deg))
    return out


def _split_one(strip, poly, sheet, margin, rotation_step_deg):
    label = str(strip.get("label", strip["id"]))
    crossings = list(strip.get("crossings", []))
    pending = [(poly, [])]   # (polygon, joins made by cuts)
    room = max(5.0, 0.01 * max(sheet))   # a cut piece fits with this much to spare
    taken = {str(j["label"] if isinstance(j, dict) else j) for j in strip.get("joins", [])}
    done = []
    n_join = 0
    while pending:
        piece, joins = pending.pop()
        ring = np.asarray(piece.exterior.coords)[:-1]
        if fits_sheet(ring, sheet=sheet, margin=margin, rotation_step_deg=rotation_step_deg,
                      diagonal=False, slack=0.0 if piece is poly else room):
            done.append((piece, joins))
            continue
        best = None
        for c in crossings:
            at = c.get("at2d")
            if at is None or not piece.buffer(1e-6).contains(Point(at)):
                continue
            if any(np.hypot(*(np.asarray(j["at2d"]) - at)) < 1e-3 for j in joins):
                continue
            res = _split_at(piece, at)
            if res is None:
                continue
            A, B, mid, seg = res
            for keep, rest in ((A, B), (B, A)):
                if fits_sheet(np.asarray(keep.exterior.coords)[:-1], sheet=sheet, margin=margin,
                              rotation_step_deg=rotation_step_deg, diagonal=False, slack=room):
                    if best is None or keep.area > best[0].area:
                        best = (keep, rest, mid, seg)
        if best is None:
            raise InputError(
                f"strip {strip['id']} ({_dims(piece)}) is longer than the {sheet[0]:g} x "
                f"{sheet[1]:g} mm sheet and has no crossing where a piece that fits could be cut off",
                hint="use a larger sheet, or more strips (shorter crossings spacing)")
        keep, rest, mid, seg = best
        n_join += 1
        while f"{label}.J{n_join}" in taken:     # the strip may carry seams J0, J1 already
            n_join += 1
        join = {"label": f"{label}.J{n_join}", "at2d": [float(mid[0]), float(mid[1])],
                "across": [list(map(float, seg.coords[0])), list(map(float, seg.coords[-1]))]}
        # an earlier cut stays with the side whose outline still runs along it
        def own(part):
            return [j for j in joins if part.distance(Point(j["at2d"])) < 1e-6]
        done.append((keep, own(keep) + [join]))
        pending.append((rest, own(rest) + [join]))
    pieces = []
    letters = "abcdefghijklmnopqrstuvwxyz"
    # order the pieces along the strip: by the position of the first crossing they hold in the list
    def first_crossing(item):
        piece = item[0].buffer(1e-6)
        for k, c in enumerate(crossings):
            if c.get("at2d") is not None and piece.contains(Point(c["at2d"])):
                return k
        return len(crossings)
    done.sort(key=first_crossing)
    for k, (piece, joins) in enumerate(done):
        P = np.asarray(shapely.geometry.polygon.orient(piece, 1.0).exterior.coords)[:-1]
        zone = piece.buffer(1e-6)
        own = [dict(c) for c in crossings if c.get("at2d") is not None and zone.contains(Point(c["at2d"]))]
        suffix = letters[k] if k < len(letters) else f"_{k}"
        # the strip's own joins: one placed at an end goes with the piece holding that end
        inherited = [j for j in strip.get("joins", [])
                     if not (isinstance(j, dict) and j.get("at2d") is not None)
                     or piece.distance(Point(j["at2d"])) < 0.5]
        pieces.append({**strip, "id": f"{strip['id']}{suffix}", "label": f"{label}{suffix}",
                       "piece_of": strip["id"], "outline2d": P.tolist(), "crossings": own,
                       "joins": inherited + joins})
    return pieces


# --------------------------------------------------------------------------------------------------
# neighbours on the surface
# --------------------------------------------------------------------------------------------------
def surface_neighbours(strips, *, tolerance=1e-6) -> dict:
    """Which strips (pieces) of one family share an edge on the surface, and how they line up.

    Two strips of a family are neighbours when at least three corners of their quads coincide in
    3D (``quads3d``). The same corners in each strip's flattened frame (``quads2d``) give, by a
    least-squares rigid fit, the rotation that turns one strip to meet the other as on the surface.

    Returns
    -------
    dict
        ``{i: [(j, angle_deg), ...]}`` in the form :func:`nest_outlines` takes.
    """
    corners = []
    for s in strips:
        q3 = np.asarray(s.get("quads3d") or [], float).reshape(-1, 3)
        q2 = np.asarray(s.get("quads2d") or [], float).reshape(-1, 2)
        if len(q3) != len(q2) or not len(q3):
            corners.append(None)
            continue
        corners.append((q3, q2))
    pts = [c[0] for c in corners if c is not None]
    if not pts:
        return {}
    allp = np.concatenate(pts)
    diag = float(np.linalg.norm(np.ptp(allp, axis=0))) or 1.0
    tol = tolerance * diag + 1e-9
    from scipy.spatial import cKDTree
    out: dict[int, list] = {}
    trees = [cKDTree(c[0]) if c is not None else None for c in corners]
    for i, ci in enumerate(corners):
        if ci is None:
            continue
        for j, cj in enumerate(corners):
            if j == i or cj is None or strips[j].get("family") != strips[i].get("family"):
                continue
            d, k = trees[j].query(ci[0], distance_upper_bound=tol)
            hit = np.isfinite(d)
            if hit.sum() < 3:
                continue
            A = ci[1][hit]            # the shared corners in i's flat frame
            B = cj[1][k[hit]]         # and in j's
            A0, B0 = A - A.mean(0), B - B.mean(0)
            if np.linalg.norm(A0) < 1e-9:
                continue
            # rotation taking i's frame to j's: angle of sum(conj(a) b) in complex form
            za = A0[:, 0] + 1j * A0[:, 1]
            zb = B0[:, 0] + 1j * B0[:, 1]
            rel = float(np.degrees(np.angle(np.sum(np.conj(za) * zb))))
            out.setdefault(i, []).append((j, rel))
    return out
