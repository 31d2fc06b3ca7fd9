"""Layout checks what it reads with the strips' own contract for an outline: a strips.json can come
from elsewhere. Each case is a polygon whose fault shapely (not the code) names."""
from __future__ import annotations

import json

import pytest
from shapely.geometry import Polygon

from fabricate.layout import read_strips
from geometry.errors import InputError

SQUARE = [[0, 0], [10, 0], [10, 10], [0, 10]]


@pytest.mark.parametrize("outline, words", [
    ([[0, 0], [10, 0], [0, 10], [12, 10]], "crosses itself"),  # a bow tie
    # a strip folded back onto itself: a ring that meets itself at a corner (valid as a ring of
    # points, not as a polygon: shapely calls it a self-intersection)
    ([[0, 0], [10, 0], [10, 10], [5, 0], [0, 10]], "crosses itself"),
    ([[0, 0], [1, 1], [2, 2], [3, 3]], "encloses no area"),
])
def test_an_outline_that_is_no_simple_polygon_is_refused_naming_the_strip(tmp_path, outline, words):
    assert not (Polygon(outline).is_valid and Polygon(outline).area > 0)  # the case is real
    path = tmp_path / "strips.json"
    path.write_text(json.dumps({"strips": [{"id": "h0", "outline2d": SQUARE},
                                           {"id": "v3b", "outline2d": outline}]}))
    with pytest.raises(InputError) as err:
        read_strips(path)
    assert "strip 1 (v3b)" in err.value.message and words in err.value.message
    assert str(err.value.path) == str(path)


def test_a_simple_outline_is_read_counter_clockwise(tmp_path):
    path = tmp_path / "strips.json"
    path.write_text(json.dumps({"strips": [{"id": "h0", "outline2d": SQUARE[::-1]}]}))
    (strip,) = read_strips(path)
    assert Polygon(strip["outline2d"]).exterior.is_ccw
