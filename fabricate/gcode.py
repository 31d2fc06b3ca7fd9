"""Laser G-code for one sheet, for GRBL 1.1 in laser mode (``$32=1``).

- Operations run engrave (labels), then score (crossing marks), then cut (outlines): nothing is
  lasered on a part after its outline is free. Cuts run inner contours before the contours around
  them; each cut contour gets all its passes before the next one starts (a part that falls out
  after the first pass must not be lasered again), engrave and score repeat the whole layer.
- Cut outlines are offset outward by half the kerf, so the part comes out its nominal size.
- Power: ``M4`` (dynamic: GRBL scales the power with the actual speed, so corners do not burn)
  with the operation's ``S``; ``M5`` before every rapid (``G0``) and at the end, so the laser is
  never on during travel even where laser mode is off.
- Travel: nearest neighbour then 2-opt over the paths of each operation; a closed contour starts
  at its vertex nearest to where the head is.
- Every line is at most 80 characters (GRBL's line buffer), every coordinate inside the bed.
- The header carries the job, the material, the settings and ``; estimated_s: SECONDS`` from the
  planner model (:mod:`fabricate.planner`).
"""
from __future__ import annotations

import time

import numpy as np
from shapely.geometry import Polygon

from geometry.errors import InputError

from .materials import Material
from .planner import Machine, plan_blocks

MAX_LINE = 80
_TWO_OPT_SWEEPS = 2      # full 2-opt sweeps per operation (most of the gain comes in the first)


def _fmt(v: float) -> str:
    s = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _clean(P) -> np.ndarray:
    P = np.round(np.asarray(P, float), 3)
    if len(P) < 2:
        return P
    keep = np.concatenate([[True], np.any(np.abs(np.diff(P, axis=0)) > 5e-4, axis=1)])
    return P[keep]


def kerf_offset(outline, kerf_mm: float) -> np.ndarray:
    """The outline offset outward by half the kerf (mitred corners), counter-clockwise, open."""
    P = np.asarray(outline, float)
    poly = Polygon(P)
    if kerf_mm <= 0:
        return P
    grown = poly.buffer(kerf_mm / 2.0, join_style="mitre", mitre_limit=3.0)
    if grown.geom_type != "Polygon":
        grown = max(grown.geoms, key=lambda g: g.area)
    ring = np.asarray(grown.exterior.coords)[:-1]
    if not Polygon(ring).exterior.is_ccw:
        ring = ring[::-1]
    return ring


# --------------------------------------------------------------------------------------------------
# ordering: nearest neighbour + 2-opt
# --------------------------------------------------------------------------------------------------
class _Item:
    """A unit of the tour: strokes drawn in order (open), or one closed contour."""

    __slots__ = ("strokes", "closed", "ring")

    def __init__(self, strokes, closed=False):
        self.strokes = strokes
        self.closed = closed
        self.ring = strokes[0] if closed else None

    def entry(self):
        return self.strokes[0][0]

    def exit(self):
        return self.strokes[-1][-1]

    def reversed(self):
        if self.closed:
            return self
        return _Item([s[::-1] for s in self.strokes[::-1]])

    def start_near(self, p):
        """Closed contour: rotated to start (and end) at its vertex nearest ``p``."""
        if not self.closed:
            return self
        R = self.ring[:-1]
        k = int(np.argmin(np.hypot(*(R - p).T)))
        R = np.roll(R, -k, axis=0)
        return _Item([np.vstack([R, R[:1]])], closed=True)


def order_items(items, start):
    """Order items for short travel: nearest neighbour, then 2-opt (segment reversals).

    The 2-opt runs a fixed number of sweeps, never a time budget: the same sheet gives the same
    G-code on an idle machine and on a loaded one.
    """
    if not items:
        return [], np.asarray(start, float)
    pos = np.asarray(start, float)
    remaining = list(range(len(items)))
    tour = []
    # nearest neighbour
    ent = np.array([it.entry() for it in items])
    ext = np.array([it.exit() for it in items])
    closed = np.array([it.closed for it in items])
    ring_pts = [it.ring[:-1] if it.closed else None for it in items]
    alive = np.ones(len(items), bool)
    for _ in range(len(items)):
        de = np.hypot(*(ent - pos).T)
        dx = np.where(closed, np.inf, np.hypot(*(ext - pos).T))
        # closed contours: distance to their nearest vertex
        for i in np.flatnonzero(closed & alive):
            de[i] = np.hypot(*(ring_pts[i] - pos).T).min()
        de[~alive] = np.inf
        dx[~alive] = np.inf
        i_e, i_x = int(np.argmin(de)), int(np.argmin(dx))
        if dx[i_x] < de[i_e]:
            it = items[i_x].reversed()
            alive[i_x] = False
        else:
            it = items[i_e].start_near(pos)
            alive[i_e] = False
        tour.append(it)
        pos = it.exit()
    tour = _two_opt(tour, np.asarray(start, float))
    return tour, tour[-1].exit()


def _two_opt(tour, start):
    m = len(tour)
    if m < 3:
        return tour
    ent = np.array([it.entry() for it in tour], float)
    ext = np.array([it.exit() for it in tour], float)
    order = np.arange(m)
    flipped = np.zeros(m, bool)
    improved = True
    sweeps = 0
    while improved and sweeps < _TWO_OPT_SWEEPS:
        improved = False
        sweeps += 1
        for i in range(m - 1):
            pe = start if i == 0 else ext[i - 1]
            js = np.arange(i + 1, m)
            nxt = np.where(js + 1 < m, 1, 0)
            en_next = ent[np.minimum(js + 1, m - 1)]
            old = np.hypot(*(pe - ent[i])) + nxt * np.hypot(*(ext[js] - en_next).T)
            new = np.hypot(*(pe - ext[js]).T) + nxt * np.hypot(*(ent[i] - en_next).T)
            gain = old - new
            k = int(np.argmax(gain))
            if gain[k] > 1e-6:
                j = int(js[k])
                # reverse positions i..j: each item flips (entry <-> exit)
                ent[i:j + 1], ext[i:j + 1] = ext[i:j + 1][::-1].copy(), ent[i:j + 1][::-1].copy()
                order[i:j + 1] = order[i:j + 1][::-1].copy()
                flipped[i:j + 1] = ~flipped[i:j + 1][::-1]
                improved = True
    return [tour[o].reversed() if f else tour[o] for o, f in zip(order, flipped)]


def travel_length(tour, start) -> float:
    """Length of the laser-off travel of an ordered tour (between items and between strokes)."""
    pos = np.asarray(start, float)
    total = 0.0
    for it in tour:
        for s in it.strokes:
            total += float(np.hypot(*(s[0] - pos)))
            pos = s[-1]
    return total


# --------------------------------------------------------------------------------------------------
# program
# --------------------------------------------------------------------------------------------------
def _containment_depth(rings) -> np.ndarray:
    """For each closed ring, how many other rings contain it (0 = outermost)."""
    polys = [Polygon(r) for r in rings]
    depth = np.zeros(len(polys), int)
    for i, p in enumerate(polys):
        rp = p.representative_point()
        for j, q in enumerate(polys):
            if i != j and q.area > p.area and q.bounds[0] <= p.bounds[0] and q.bounds[2] >= p.bounds[2] \
                    and q.contains(rp):
                depth[i] += 1
    return depth


class _Emitter:
    def __init__(self, bed):
        self.lines = []
        self.bed = bed
        self.pos = np.zeros(2)
        self.laser = False
        self.sync = False
        self.moves = []     # (x, y, feed, rapid, sync_before)
        self.feed = None
        self.cut_mm = 0.0
        self.travel_mm = 0.0

    def emit(self, line: str):
        if len(line) > MAX_LINE:
            raise AssertionError(f"G-code line over {MAX_LINE} characters: {line!r}")
        self.lines.append(line)

    def _check(self, p):
        if not (-1e-9 <= p[0] <= self.bed[0] + 1e-9 and -1e-9 <= p[1] <= self.bed[1] + 1e-9):
            raise InputError(f"a path point ({p[0]:.3f}, {p[1]:.3f}) lies outside the "
                             f"{self.bed[0]:g} x {self.bed[1]:g} mm bed",
                             hint="use a sheet no larger than the bed, and a margin of at least half the kerf")

    def rapid(self, p):
        if self.laser:
            self.off()
        if np.hypot(*(p - self.pos)) < 5e-4:
            return
        self._check(p)
        self.emit(f"G0 X{_fmt(p[0])} Y{_fmt(p[1])}")
        self.moves.append((p[0], p[1], 0.0, True, self.sync))
        self.travel_mm += float(np.hypot(*(p - self.pos)))
        self.sync = False
        self.pos = p

    def on(self, power):
        self.emit(f"M4 S{int(power)}")
        self.laser = True
        self.sync = True

    def off(self):
        self.emit("M5")
        self.laser = False
        self.sync = True

    def burn(self, P, power, feed):
        self.rapid(P[0])
        self.on(power)
        Q = np.asarray(P, float)[1:]
        if len(Q):
            prev = np.vstack([self.pos[None, :], Q[:-1]])
            step = np.hypot(Q[:, 0] - prev[:, 0], Q[:, 1] - prev[:, 1])
            inside = ((Q >= -1e-9) & (Q <= np.asarray(self.bed, float) + 1e-9)).all()
            if (step < 5e-4).any() or not inside:
                self._burn_points(Q, feed)     # points to skip, or one outside: point by point
            else:
                # the same lines as point by point, formatted in one pass (the usual case)
                xs, ys = Q[:, 0].tolist(), Q[:, 1].tolist()
                lines = [f"G1 X{_fmt(x)} Y{_fmt(y)}" for x, y in zip(xs, ys)]
                lines[0] += f" F{_fmt(feed)}"
                for line in lines:
                    self.emit(line)
                self.feed = feed
                self.moves.append((Q[0, 0], Q[0, 1], feed, False, self.sync))
                self.moves.extend((x, y, feed, False, False) for x, y in zip(xs[1:], ys[1:]))
                for d in step.tolist():
                    self.cut_mm += d
                self.sync = False
                self.pos = Q[-1]
        self.off()

    def _burn_points(self, Q, feed):
        first = True
        for p in Q:
            if np.hypot(*(p - self.pos)) < 5e-4:
                continue
            self._check(p)
            f = f" F{_fmt(feed)}" if first or self.feed != feed else ""
            self.emit(f"G1 X{_fmt(p[0])} Y{_fmt(p[1])}{f}")
            self.feed = feed
            first = False
            self.moves.append((p[0], p[1], feed, False, self.sync))
            self.cut_mm += float(np.hypot(*(p - self.pos)))
            self.sync = False
            self.pos = p


def sheet_gcode(arts, material: Material, *, machine: Machine = Machine(), job_name: str = "",
                sheet_index: int = 0, sheet_count: int = 1, start=(0.0, 0.0)) -> tuple:
    """G-code of one sheet.

    Parameters
    ----------
    arts : list of fabricate.artwork.StripArt
        The sheet's placed artwork (sheet frame = bed frame, mm).
    material : Material
    machine : Machine
        Bed size and the motion settings the time estimate uses.
    job_name : str
    sheet_index, sheet_count : int
        For the header (0-based index).
    start : (2,) float
        Where the head is when the program starts.

    Returns
    -------
    text : str
    summary : dict
        ``estimated_s``, ``travel_mm``, ``burn_mm``, ``lines``, ``paths`` per operation.
    """
    t0 = time.perf_counter()
    em = _Emitter(tuple(machine.bed))
    em.pos = np.asarray(start, float)
    pos = em.pos.copy()
    plan = {}
    # engrave: one item per label (its strokes in order); score: one per mark line
    engrave = [_Item([c for c in map(_clean, g) if len(c) >= 2]) for a in arts for g in a.engraves]
    engrave = [it for it in engrave if it.strokes]
    score = [_Item([c]) for c in map(_clean, (s for a in arts for s in a.scores)) if len(c) >= 2]
    rings = []
    for a in arts:
        R = _clean(kerf_offset(a.outline, material.kerf_mm))
        rings.append(np.vstack([R, R[:1]]))
    for name, items in (("engrave", engrave), ("score", score)):
        tour, pos = order_items(items, pos)
        plan[name] = tour
    # cuts: deepest contours first, each depth level ordered for travel
    depth = _containment_depth(rings) if rings else np.zeros(0, int)
    cut_tour = []
    for level in sorted(set(depth.tolist()), reverse=True):
        items = [_Item([rings[i]], closed=True) for i in np.flatnonzero(depth == level)]
        tour, pos = order_items(items, pos)
        cut_tour += tour
    plan["cut"] = cut_tour

    body_start = len(em.lines)
    em.emit("G21")
    em.emit("G90")
    em.emit("G94")
    em.emit("M5")
    counts = {}
    for name in ("engrave", "score", "cut"):
        op = material.operation(name)
        tour = plan[name]
        counts[name] = sum(len(it.strokes) for it in tour)
        if not tour:
            continue
        em.emit(f"; op: {name} S{op.power} F{_fmt(op.speed)} passes {op.passes}")
        if name == "cut":
            for it in tour:
                for _ in range(op.passes):
                    em.burn(it.strokes[0], op.power, op.speed)
        else:
            for _ in range(op.passes):
                for it in tour:
                    for s in it.strokes:
                        em.burn(s, op.power, op.speed)
    if em.laser or em.lines[-1] != "M5":
        em.off()
    body = em.lines[body_start:]
    moves = np.array([m[:3] for m in em.moves], float).reshape(-1, 3)
    rapid = np.array([m[3] for m in em.moves], bool)
    sync = np.array([m[4] for m in em.moves], bool)
    est = plan_blocks(moves[:, :2], moves[:, 2], rapid=rapid, sync_before=sync, machine=machine,
                      start=start).total_s if len(moves) else 0.0
    header = [
        "; Leafweave laser job",
        f"; job: {job_name}"[:MAX_LINE],
        f"; sheet: {sheet_index + 1} of {sheet_count}",
        f"; material: {material.name} - {material.description}"[:MAX_LINE],
        f"; kerf_mm: {_fmt(material.kerf_mm)} (cut outlines offset outward by half)",
    ]
    for name in ("engrave", "score", "cut"):
        op = material.operation(name)
        header.append(f"; {name}: M4 S{op.power} F{_fmt(op.speed)} passes {op.passes} "
                      f"paths {counts[name]}")
    header += [
        f"; bed_mm: {_fmt(machine.bed[0])} x {_fmt(machine.bed[1])}",
        "; requires: GRBL 1.1 laser mode ($32=1), $30=1000",
        f"; estimated_s: {est:.1f}",
        f"; burn_mm: {em.cut_mm:.0f} travel_mm: {em.travel_mm:.0f}",
    ]
    text = "\n".join(header + body) + "\n"
    summary = {"estimated_s": round(est, 1), "burn_mm": round(em.cut_mm, 1),
               "travel_mm": round(em.travel_mm, 1), "lines": len(header) + len(body),
               "paths": counts, "timings_s": {"gcode": round(time.perf_counter() - t0, 3)}}
    return text, summary


def estimate_gcode_seconds(text: str, machine: Machine = Machine()) -> float:
    """Planner-model time of a G-code program in the subset :mod:`fabricate.gcode_check` accepts."""
    from .gcode_reader import parse_moves
    moves = parse_moves(text)
    if not moves["points"].size:
        return 0.0
    return plan_blocks(moves["points"], moves["feed"], rapid=moves["rapid"],
                       sync_before=moves["sync"], machine=machine).total_s
