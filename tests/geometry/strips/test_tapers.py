"""Tapered tips: the rungs an open strip narrows through to its end are not counted as too narrow."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from geometry.conformal import conformal_map
from geometry.strips import build_strips
from geometry.strips.widths import beyond_tapers
from rig.strips_stage import scaled_to_size
from tests.geometry.meshes import dumbbell


def _strip(rungs, closed=False):
    """A flat strip whose rung ``j`` runs from ``(j, 0)`` to ``(j, rungs[j])``."""
    r = np.asarray(rungs, float)
    j = np.arange(len(r) - 1)
    q = np.stack([np.stack([j, 0 * j], 1), np.stack([j + 1, 0 * j], 1), np.stack([j + 1, r[1:]], 1),
                  np.stack([j, r[:-1]], 1)], axis=1).astype(float)
    return SimpleNamespace(quads2d=q, closed=closed)


def test_only_a_narrowing_after_the_strip_has_widened_counts():
    s = _strip([0, 1, 2, 2.5, 4, 5, 2, 5, 4, 2, 1, 0])
    out = beyond_tapers(s, 3.0)
    assert out.shape == (10,)  # the inner rungs: the two end rungs apart
    assert out.sum() == 1 and out[5]  # the 2 mm rung between 5 mm ones
    # A strip that widens from both ends and turns before the minimum is all taper: none beyond.
    assert beyond_tapers(_strip([0, 1, 2, 1, 0]), 3.0).sum() == 0
    # One that stops widening is no taper from there: a strip too narrow all along counts.
    assert beyond_tapers(_strip([0, 2, 2, 2, 2, 0]), 3.0).tolist() == [False, True, True, False]
    # A tip that narrows again before the end is no taper there.
    assert beyond_tapers(_strip([0, 2, 1, 4, 4, 0]), 3.0).sum() == 1
    # A closed strip has no tips.
    assert beyond_tapers(_strip([2, 4, 4, 2], closed=True), 3.0).sum() == 2


def test_a_long_dumbbells_narrow_rungs_are_its_meridians_tapering_to_the_poles():
    V, F = dumbbell(length=3.0, neck=0.15)
    cmap, _ = scaled_to_size(conformal_map(V, F), 200.0)
    ss = build_strips(cmap, 24, 24, min_width=3.0)
    mw = ss.report["min_width"]
    # 49 before the strips' contract (issue 23): every meridian ends at a pole; the contract lets a
    # tip taper over its last 3 rungs and cuts a longer taper back to them (17 left, all tips).
    assert sum(mw["narrow_rungs"].values()) > 10
    assert sum(mw["narrow_rungs_beyond_tapers"].values()) == 0
    for s in ss.strips:  # every rung under 3 mm is within the last 3 at an end
        r = np.r_[np.linalg.norm(s.quads2d[:, 3] - s.quads2d[:, 0], axis=1),
                  np.linalg.norm(s.quads2d[-1, 2] - s.quads2d[-1, 1])]
        seam = {j["end"] for j in s.joins if j["label"].endswith(".J0")}
        inner = r[0 if "start" in seam else 3:len(r) if "end" in seam else len(r) - 3]
        assert (inner >= 3.0 * (1 - 1e-9)).all(), s.id
