"""Checks of a nesting against geometry the nesters do not compute (shapely, recomputed here)."""
from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon

from fabricate.nesting import check_nesting


def placed_polygons(outlines, nesting):
    """``[(sheet, placed polygon)]`` in placement order."""
    return [(p.sheet, Polygon(p.apply(outlines[p.index]))) for p in nesting.placements]


def assert_nesting_valid(outlines, nesting, *, rotations_only=False):
    """Every part once, moved rigidly, inside the margin, at least the spacing from the others on
    its sheet, and passing the layout's own exact check; with ``rotations_only`` never mirrored."""
    W, H = nesting.sheet
    m, s = nesting.margin, nesting.spacing
    placed = placed_polygons(outlines, nesting)
    assert len(placed) == len(outlines)
    assert sorted(p.index for p in nesting.placements) == list(range(len(outlines)))
    for (_, poly), outline in zip(placed, outlines):
        # rigid motion: the area is kept
        assert poly.area == pytest.approx(Polygon(outline).area, rel=1e-9)
        x0, y0, x1, y1 = poly.bounds
        assert x0 >= m - 1e-6 and y0 >= m - 1e-6 and x1 <= W - m + 1e-6 and y1 <= H - m + 1e-6
    for i in range(len(placed)):
        for j in range(i + 1, len(placed)):
            if placed[i][0] == placed[j][0]:
                assert placed[i][1].distance(placed[j][1]) >= s - 1e-6, (i, j)
    if rotations_only:   # a rotation: never mirrored (a strip has a printed side)
        for p in nesting.placements:
            assert np.linalg.det(p.matrix()[:, :2]) == pytest.approx(1.0)
    assert check_nesting(outlines, nesting) == []
