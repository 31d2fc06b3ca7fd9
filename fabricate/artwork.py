"""What is lasered on one strip: the outline (cut), crossing marks (score) and labels (engrave).

All in the strip's own flattened frame (millimetres, as in ``strips.json``); the nesting then moves
the whole artwork rigidly onto a sheet.

- **Cut**: the strip's outline, a closed counter-clockwise polygon.
- **Score**: at every crossing a line across the strip through the crossing point, over 70% of the
  strip's width so the edges stay whole. Solid when this strip goes *over* its partner there, broken
  into three dashes when it goes *under*.
- **Engrave** (single-line font): the partner's label beside each crossing mark, the strip's own
  label once, and join labels at cut ends (pieces of a strip split at a sheet's length, closed loops
  opened at one cut), so matching ends find each other.

Labels are placed only where their box lies inside the strip (0.5 mm in from the edge) and clear of
the marks and other labels. A label reads along the strip where there is room, else turned across it
(where marks crowd, for a narrow partner, it then needs only its height of the strip's length); a
label that finds no room is reported in ``skipped``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon

from .nesting import _local_tangent, cross_section
from .single_line_font import text_polylines, text_width

INSET = 0.5        # labels keep this far inside the strip's edge, mm
MARK_FRACTION = 0.7


@dataclass
class StripArt:
    """The lasered content of one strip (or piece), strip frame.

    Attributes
    ----------
    key : str
        The piece's id.
    label : str
    outline : (n, 2) float
        Closed counter-clockwise polygon, first point not repeated.
    scores : list of (k, 2) float
        Crossing marks, open polylines.
    engraves : list of list of (k, 2) float
        Labels; each label is a list of strokes, drawn in order.
    skipped : list of str
        Labels that found no room on the strip.
    """

    key: str
    label: str
    outline: np.ndarray
    scores: list = field(default_factory=list)
    engraves: list = field(default_factory=list)
    skipped: list = field(default_factory=list)


def _text_box(center, u, width, height) -> Polygon:
    n = np.array([-u[1], u[0]])
    hw, hh = width / 2.0, height / 2.0
    c = np.asarray(center, float)
    return Polygon([c - u * hw - n * hh, c + u * hw - n * hh, c + u * hw + n * hh, c - u * hw + n * hh])


def _reading_direction(u) -> np.ndarray:
    """Of the two directions along the strip, the one pointing right (or up), so text reads."""
    u = np.asarray(u, float)
    return -u if (u[0] < -1e-9 or (abs(u[0]) <= 1e-9 and u[1] < 0)) else u


def _across(u) -> np.ndarray:
    """The reading direction of text turned across a strip that runs along ``u``."""
    return _reading_direction(np.array([-u[1], u[0]]))


class _Placer:
    def __init__(self, poly: Polygon):
        self.room = poly.buffer(-INSET)
        shapely.prepare(self.room)
        self.taken = []
        self.bounds = np.zeros((0, 4))

    def free(self, box: Polygon) -> bool:
        if not self.room.contains(box):
            return False
        if not self.taken:
            return True
        x0, y0, x1, y1 = box.bounds
        b = self.bounds
        near = np.flatnonzero((b[:, 0] <= x1) & (b[:, 2] >= x0) & (b[:, 1] <= y1) & (b[:, 3] >= y0))
        return not any(box.intersects(self.taken[i]) for i in near)

    def take(self, geom):
        self.taken.append(geom)
        self.bounds = np.vstack([self.bounds, geom.bounds])

    def place(self, text, centers, u, heights):
        """First (center, height) of the candidates where the text's box is free; strokes or None.

        ``centers`` holds points, or (point, direction) pairs that override ``u``; a callable
        ``centers(h)`` gives them per text height.
        """
        for h in heights:
            w = text_width(text, h)
            for c in (centers(h) if callable(centers) else centers):
                c, u = (c if isinstance(c, tuple) else (c, u))
                box = _text_box(c, u, w + 0.4 * h, h * 1.3)
                if self.free(box):
                    self.take(box)
                    ang = float(np.arctan2(u[1], u[0]))
                    return text_polylines(text, h, origin=c, angle=ang, anchor="center")
        return None


def _centreline(strip: dict, poly: Polygon) -> np.ndarray:
    """Points along the strip's middle, in order: quad centres if given, else crossings."""
    quads = strip.get("quads2d") or []
    try:
        Q = np.asarray(quads, float)
    except (TypeError, ValueError):
        Q = np.zeros((0,))
    if Q.ndim == 3 and Q.shape[1:] == (4, 2) and np.isfinite(Q).all():
        C = Q.mean(axis=1)
        C = C[shapely.contains_xy(poly, C[:, 0], C[:, 1])]   # a piece keeps only its own quads
        if len(C) >= 2:
            return C
    cr = [np.asarray(c["at2d"], float) for c in strip.get("crossings", []) if c.get("at2d") is not None]
    cr = [c for c in cr if poly.buffer(1e-6).contains(Point(c))]
    if len(cr) >= 2:
        return np.array(cr)
    p = poly.point_on_surface()
    return np.array([[p.x, p.y]])


def _ends(poly: Polygon, line: np.ndarray):
    """The two end points of the strip along its centre line, and unit tangents pointing inward."""
    if len(line) >= 2:
        a, b = line[0], line[-1]
    else:
        hull = np.asarray(poly.convex_hull.exterior.coords)
        d = np.linalg.norm(hull[:, None] - hull[None], axis=2)
        i, j = np.unravel_index(np.argmax(d), d.shape)
        a, b = hull[i], hull[j]
    out = []
    for p, q in ((a, line[1] if len(line) >= 2 else b), (b, line[-2] if len(line) >= 2 else a)):
        # walk from the centre-line end out to the outline along the strip; near an end the
        # outline's own principal axis points across, so the direction comes from the centre line
        u = (q - p) / max(np.linalg.norm(q - p), 1e-12)
        ray = LineString([p, p - u * 1e4])
        hit = poly.exterior.intersection(ray)
        pts = [np.asarray(g.coords[0]) for g in getattr(hit, "geoms", [hit]) if not g.is_empty]
        tip = min(pts, key=lambda q: np.linalg.norm(q - p)) if pts else p
        out.append((tip, u))
    return out


def _tangent_function(poly: Polygon, line: np.ndarray):
    """Direction along the strip at a point: from the ordered centre line when there is one (quad
    centres: cheap and exact enough), else from the outline around the point."""
    if len(line) < 3:
        return lambda p: _local_tangent(poly, p)
    n = len(line)

    def tangent(p):
        k = int(np.argmin(np.hypot(*(line - np.asarray(p, float)).T)))
        d = line[min(k + 1, n - 1)] - line[max(k - 1, 0)]
        norm = float(np.hypot(*d))
        return d / norm if norm > 1e-12 else _local_tangent(poly, p)

    return tangent


def strip_artwork(strip: dict) -> StripArt:
    """The cut, score and engrave geometry of one strip (or piece) from ``strips.json``."""
    P = np.asarray(strip["outline2d"], float)
    poly = Polygon(P)
    if not poly.exterior.is_ccw:
        P = P[::-1]
        poly = Polygon(P)
    label = str(strip.get("label", strip["id"]))
    art = StripArt(key=str(strip["id"]), label=label, outline=P)
    placer = _Placer(poly)
    zone = poly.buffer(1e-6)
    line = _centreline(strip, poly)
    tangent_at = _tangent_function(poly, line)

    # crossings: the mark first (it has a fixed place), then the partner's label beside it
    marks = []
    for c in strip.get("crossings", []):
        at = c.get("at2d")
        if at is None or not zone.contains(Point(at)):
            continue
        at = np.asarray(at, float)
        u = tangent_at(at)
        seg = cross_section(poly, at, u)
        if seg is None:
            continue
        a, b = np.asarray(seg.coords[0]), np.asarray(seg.coords[-1])
        width = float(np.linalg.norm(b - a))
        mid = (a + b) / 2.0
        half = (b - a) * MARK_FRACTION / 2.0
        s0, s1 = mid - half, mid + half
        if c.get("over", True):
            art.scores.append(np.array([s0, s1]))
        else:  # broken line: three dashes
            for f0, f1 in ((0.0, 0.25), (0.375, 0.625), (0.75, 1.0)):
                art.scores.append(np.array([s0 + (s1 - s0) * f0, s0 + (s1 - s0) * f1]))
        placer.take(LineString([s0, s1]).buffer(0.3))
        marks.append((at, u, width, str(c.get("with", "?"))))

    # joins: at the cut they name (dict with at2d), or at the strip's ends (plain labels)
    joins = list(strip.get("joins", []))
    plain = [j for j in joins if isinstance(j, str)] + [
        str(j["label"]) for j in joins if isinstance(j, dict) and j.get("at2d") is None]
    placed_joins = []
    for j in joins:
        if isinstance(j, dict) and j.get("at2d") is not None:
            at = np.asarray(j["at2d"], float)
            if j.get("across") is not None:   # a cut made by split_strips: along is across's normal
                d = np.subtract(*np.asarray(j["across"], float)[::-1])
                u = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-12)
            else:
                u = tangent_at(at)
            # inward: the side of the cut where the strip is
            u = u if poly.contains(Point(at + u * 1.0)) else -u
            placed_joins.append((str(j["label"]), at, u))
    end_points = _ends(poly, line) if plain else []
    if len(plain) == 1 and end_points:
        plain = plain * 2          # one label for a closed loop: the same at both ends
    for text, (tip, u) in zip(plain, end_points):
        placed_joins.append((text, tip, u))
    for text, at, inward in placed_joins:
        u = inward
        ur = _reading_direction(u)
        seg = cross_section(poly, at + inward * 0.5, u)
        width = float(seg.length) if seg is not None else 10.0
        h = float(np.clip(0.3 * width, 1.2, 5.0))
        across = _across(u)

        def cands(hh, at=at, inward=inward, ur=ur, across=across, text=text):
            along = at + inward * (text_width(text, hh) / 2.0 + 0.6 * hh + 0.8)
            # turned across the strip it needs only its height of the strip's length
            turned = at + inward * (0.65 * hh + 0.8)
            return [(along, ur), (turned, across)]

        strokes = placer.place(text, cands, ur, [h, 0.75 * h, 0.5 * h])
        if strokes:
            art.engraves.append(strokes)
        else:
            art.skipped.append(f"join label {text}")

    # the strip's own label: the first free spot along the centre line, largest size first
    if len(line) >= 2:
        mids = list((line[:-1] + line[1:]) / 2.0) + list(line)
        order = np.argsort(np.abs(np.arange(len(mids)) - 0.25 * len(mids)))
        centers = [mids[i] for i in order]
    else:
        centers = list(line)
    spots = []
    for c in centers[:40]:
        u = _reading_direction(tangent_at(c))
        seg = cross_section(poly, c, u)
        width = float(seg.length) if seg is not None else 10.0
        spots.append((c, u, float(np.clip(0.45 * width, 1.5, 8.0))))
    strokes = None
    # along the strip anywhere first; turned across it (between crowded marks) only where no spot
    # along has room, since a turned label takes a gap a partner label could use
    for turned in (False, True):
        for c, u, h in spots:
            d = _across(u) if turned else u
            sizes = [0.5 * h, 0.35 * h] if turned else [h, 0.7 * h, 0.5 * h]
            strokes = placer.place(label, [(c, d)], d, sizes)
            if strokes:
                break
        if strokes:
            break
    if strokes:
        art.engraves.append(strokes)
    else:
        art.skipped.append(f"strip label {label}")

    # partner labels last: beside their mark, on whichever side has room
    for at, u, width, partner in marks:
        ur = _reading_direction(u)
        h = float(np.clip(0.25 * width, 1.2, 4.0))

        across = _across(ur)

        def sides(hh, at=at, ur=ur, across=across, partner=partner):
            off = text_width(partner, hh) / 2.0 + 0.25 * hh + 0.8
            # where marks crowd (a narrow partner), turned across the strip the label needs only
            # its height of the strip's length
            turned = 0.65 * hh + 0.5
            return [(at + ur * off, ur), (at - ur * off, ur),
                    (at + ur * turned, across), (at - ur * turned, across)]

        strokes = placer.place(partner, sides, ur, [h, 0.75 * h])
        if strokes:
            art.engraves.append(strokes)
        else:
            art.skipped.append(f"crossing label {partner}")
    return art


def transform_art(art: StripArt, matrix) -> StripArt:
    """The artwork moved by the 2x3 affine ``matrix`` (a nesting placement)."""
    M = np.asarray(matrix, float)

    def f(P):
        return np.asarray(P, float) @ M[:, :2].T + M[:, 2]

    return StripArt(key=art.key, label=art.label, outline=f(art.outline),
                    scores=[f(s) for s in art.scores],
                    engraves=[[f(s) for s in group] for group in art.engraves],
                    skipped=list(art.skipped))

