"""Checks shared by the strips tests: what every woven strip set must satisfy."""
from __future__ import annotations

import numpy as np
from shapely.geometry import Polygon


def assert_crossings_paired(ss, atol: float | None = None) -> int:
    """Every outline is simple, and every crossing stands exactly once on its partner strip, on
    the other side (over against under), and with ``atol`` at the same 3D point within it.
    Returns the crossings seen (each counted on both strips)."""
    by_id = {s.id: s for s in ss.strips}
    seen = 0
    for s in ss.strips:
        assert Polygon(s.outline2d).is_valid, f"{s.id} overlaps itself"
        for c in s.crossings:
            back = [d for d in by_id[c["with"]].crossings if d["cell"] == c["cell"]]
            assert len(back) == 1 and back[0]["with"] == s.id and back[0]["over"] != c["over"]
            if atol is not None:
                assert np.allclose(back[0]["at3d"], c["at3d"], atol=atol)
            seen += 1
    return seen
