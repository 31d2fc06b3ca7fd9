"""What is lasered on a strip: marks through every crossing, labels inside the strip, the font."""
from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString, Point, Polygon

from fabricate.artwork import strip_artwork
from fabricate.single_line_font import supported_characters, text_polylines, text_width
from tests.fabricate.strip_fixtures import arc_strip, wavy_strip


def test_marks_cross_the_strip_at_every_crossing_solid_over_broken_under():
    strip = arc_strip(300.0, 16.0, 40.0, sid="h3", pitch=16.0)
    art = strip_artwork(strip)
    poly = Polygon(strip["outline2d"])
    over = sum(1 for c in strip["crossings"] if c["over"])
    under = len(strip["crossings"]) - over
    assert len(art.scores) == over + 3 * under
    for c in strip["crossings"]:
        at = Point(c["at2d"])
        near = [s for s in art.scores if LineString(s).distance(at) < 2.5]
        assert near, c
        # across the strip: perpendicular to the arc, i.e. along the radius through the point
        s = max(near, key=lambda s: LineString(s).length)
        d = (s[1] - s[0]) / np.linalg.norm(s[1] - s[0])
        radial = np.asarray(c["at2d"]) / np.linalg.norm(c["at2d"])
        assert abs(float(np.dot(d, radial))) > 0.999
    total = sum(LineString(s).length for s in art.scores)
    assert total == pytest.approx((over + 0.75 * under) * 0.7 * 16.0, rel=0.02)
    for s in art.scores:
        assert poly.contains(LineString(s))


def test_labels_lie_inside_the_strip_and_name_the_partners():
    strip = wavy_strip(300.0, 20.0, 6.0, 300.0, sid="v7", pitch=20.0, partner="h", closed=True)
    art = strip_artwork(strip)
    inner = Polygon(strip["outline2d"]).buffer(-0.4)
    for group in art.engraves:
        for s in group:
            assert inner.contains(LineString(s))
    # every partner label, the own label and the seam label at both ends found room
    assert art.skipped == []
    expected = len(strip["crossings"]) + 1 + 2
    assert len(art.engraves) == expected


def test_crowded_marks_get_their_labels_turned_across_the_strip():
    # Crossings 4 mm apart on a 12 mm strip: a partner label along the strip (about 6 mm long at
    # its smallest) cannot sit between two marks, but turned across it needs only its height.
    strip = wavy_strip(120.0, 12.0, 0.0, 300.0, sid="h3", pitch=4.0, partner="v")
    art = strip_artwork(strip)
    assert len(strip["crossings"]) >= 25
    # the strip's own label finds a place, and all but two partner labels (each gap between two marks has room for one)
    assert not [x for x in art.skipped if x.startswith("strip label")]
    assert len(art.skipped) <= 2   # measured 2 of 30 (30 of 30 and the strip label before)
    inner = Polygon(strip["outline2d"]).buffer(-0.4)
    marks = [LineString(m) for m in art.scores]
    for group in art.engraves:
        ink = LineString(np.concatenate(group))
        assert inner.contains(ink.envelope.intersection(inner.envelope)) or inner.contains(ink)
        for s in group:
            assert inner.contains(LineString(s))
            assert not any(LineString(s).intersects(m) for m in marks)
    # most partner labels read across the strip (it runs along x): their strokes span more y than x
    turned = sum(1 for g in art.engraves[1:]
                 if np.ptp(np.concatenate(g)[:, 1]) > np.ptp(np.concatenate(g)[:, 0]))
    assert turned >= len(strip["crossings"]) // 2


def test_font_covers_label_characters_and_scales():
    for ch in "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ-.+:/_()":
        assert ch in supported_characters()
    lines = text_polylines("H3.J1", 6.0)
    P = np.concatenate(lines)
    assert P[:, 1].min() == pytest.approx(0.0) and P[:, 1].max() == pytest.approx(6.0)
    assert P[:, 0].max() == pytest.approx(text_width("H3.J1", 6.0), abs=1e-9)
    # twice the height: twice the size
    assert text_width("v12", 8.0) == pytest.approx(2 * text_width("v12", 4.0))
    # lower case is drawn as small capitals, distinct from the capitals
    small = np.concatenate(text_polylines("h", 6.0))
    assert small[:, 1].max() == pytest.approx(0.7 * 6.0)
    # centred and turned text keeps its shape
    c = np.concatenate(text_polylines("AB", 5.0, origin=(10, 10), angle=np.pi / 2, anchor="center"))
    assert c.mean(0) == pytest.approx([10.0, 10.0], abs=2.0)
    assert np.ptp(c[:, 0]) == pytest.approx(5.0, abs=1e-9)
