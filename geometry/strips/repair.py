"""Repairs of a flattened strip that would break the contract (:mod:`geometry.strips.contract`).

Two repairs, both local to the strip and made before the marks are placed:

- **narrow runs** (:func:`width_segments`): where the strip is narrower than the minimum width
  beyond its tips, it ends earlier. A single narrow rung (a pinch) becomes the meeting rung of two
  pieces joined end to end, each tapering to it; a run of narrow rungs (a thin tail, or a waist
  narrow over several quads) is left out, the quads between its rungs along with it, and the
  strip ends before it and begins again after (a tail that reaches the strip's end is cut off).
  The surface under a dropped run is bare: its crossings are dropped on both partners.
- **folds** (:func:`geometry.strips.flatten.split_overlapping`): where the flattening would lie on
  itself, the strip is cut into pieces joined end to end.
"""
from __future__ import annotations

import numpy as np

from .contract import TIP_RUNGS, rung_widths

__all__ = ["width_segments"]


def width_segments(Q2, closed: bool, min_width: float | None):
    """The parts of a flattened strip kept so that no rung beyond its tips is under ``min_width``.

    Parameters
    ----------
    Q2 : (n, 4, 2) float
    closed : bool
        A closed strip (its two end rungs are one, the seam): every rung counts.
    min_width : float or None

    Returns
    -------
    segments : list of (a, b, start, end)
        Quads ``a:b`` kept, in order; ``start`` and ``end`` say what the part's first and last rung
        are: ``"end"`` the strip's own end (open strips), ``"seam"`` the seam of a closed strip,
        ``"pinch"`` a narrow rung where it meets the next part end to end, ``"gap"`` the edge of a
        run left out.
    dropped : list of (a, b, narrowest)
        The quads left out (``a:b``) and the narrowest rung of each run (mm); a pinch cut is
        ``(i, i, width)``.
    """
    n = len(Q2)
    outer = "seam" if closed else "end"
    if not min_width or n == 0:
        return [(0, n, outer, outer)], []
    r = rung_widths(Q2)
    narrow = r < min_width * (1 - 1e-9)
    counts = narrow.copy()
    if not closed:  # an open strip's tips may taper
        counts[:TIP_RUNGS] = False
        counts[n + 1 - TIP_RUNGS:] = False
    if not counts.any():
        return [(0, n, outer, outer)], []
    # Runs of narrow rungs (consecutive indices) that hold a rung that counts.
    idx = np.flatnonzero(narrow)
    breaks = np.flatnonzero(np.diff(idx) > 1)
    runs = [(int(idx[a]), int(idx[b])) for a, b in zip(np.r_[0, breaks + 1], np.r_[breaks, len(idx) - 1])]
    runs = [(i, j) for i, j in runs if counts[i:j + 1].any()]
    keep = np.ones(n, bool)  # quads kept
    kind = {0: outer, n: outer}  # what each part boundary (a rung) is
    dropped = []
    for i, j in runs:
        lo, hi = i, j
        if not closed:  # a narrow tail that reaches the strip's end goes with it
            if narrow[:lo + 1].all():
                lo = 0
            if narrow[hi:].all():
                hi = n
        if hi > lo:
            keep[lo:hi] = False
            kind[lo] = kind[hi] = "gap"
            dropped.append((lo, hi, float(r[lo:hi + 1].min())))
        else:  # one narrow rung: two parts meet there, each tapering to it
            kind[lo] = "gap" if lo in (0, n) else "pinch"
            dropped.append((lo, lo, float(r[lo])))
    segments = []
    q = 0
    while q < n:
        if not keep[q]:
            q += 1
            continue
        a = q
        q += 1
        while q < n and keep[q] and kind.get(q) != "pinch":
            q += 1
        segments.append((a, q, kind.get(a, "gap"), kind.get(q, "gap")))
    return segments, dropped
