"""Repairs of a flattened strip that would break the contract (:mod:`geometry.strips.contract`).

Two repairs, both local to the strip and made before the marks are placed:

- **narrow runs** (:func:`width_segments`): where the strip is narrower than the minimum width
  beyond its tips, it ends earlier. A run of up to 5 narrow rungs (a pinch) is cut at its middle
  rung: two pieces joined end to end there, each ending in a tip of at most 3 narrow rungs; a
  longer run (a long waist) keeps a 3-rung tip on each side and the quads between are left out,
  the strip ending before and beginning again after; a thin tail at an open strip's end is cut
  back to a 3-rung tip (the strip ends earlier, at the same junction or fork). The surface under
  quads left out is bare: their crossings are dropped on both partners. Quads no cut can mend
  (:func:`unfit_quads`) are left out the same way.
- **folds** (:func:`geometry.strips.flatten.split_overlapping`): where the flattening would lie on
  itself, the strip is cut into pieces joined end to end.
"""
from __future__ import annotations

import numpy as np

from .contract import TIP_RUNGS, rung_widths

__all__ = ["width_segments"]


def unfit_quads(Q3, Q2, diag02=None):
    """Quads no cut can mend, ``(n,) bool``: the flattening could not keep a side (a side as cut
    more than 0.1% off its 3D side: a triangle whose sides admit none), or the quad's own outline
    as written is no simple polygon with area (folded over on itself, or a sliver with none).
    Tip quads, with two corners in one point, are triangles and fit. With ``diag02`` (the fold
    diagonals), a quad one of whose two triangles turns clockwise is unfit too."""
    import shapely

    from .contract import written
    from .flatten_report import SIDE_TOLERANCE

    Q3, Q2 = written(Q3), written(Q2)
    pairs = ((0, 1), (1, 2), (2, 3), (3, 0))
    l3 = np.stack([np.linalg.norm(Q3[:, j] - Q3[:, i], axis=1) for i, j in pairs], axis=1)
    l2 = np.stack([np.linalg.norm(Q2[:, j] - Q2[:, i], axis=1) for i, j in pairs], axis=1)
    off = ((np.abs(l2 - l3) > SIDE_TOLERANCE * l3) & (l3 > 1e-3)).any(axis=1)
    polys = shapely.polygons(Q2)
    bad = ~shapely.is_valid(polys) | ~(shapely.area(polys) > 0)
    if diag02 is not None:
        from .contract import folded_quads

        bad |= folded_quads(Q2, diag02)
    return off | bad


def width_segments(Q2, closed: bool, min_width: float | None, unfit=None):
    """The parts of a flattened strip kept so that no rung beyond its tips is under ``min_width``.

    Parameters
    ----------
    Q2 : (n, 4, 2) float
    closed : bool
        A closed strip (its two end rungs are one, the seam): every rung counts.
    min_width : float or None
    unfit : (n,) bool, optional
        Quads to leave out whatever their width (:func:`unfit_quads`).

    Returns
    -------
    segments : list of (a, b, start, end)
        Quads ``a:b`` kept, in order; ``start`` and ``end`` say what the part's first and last rung
        are: ``"end"`` the strip's own end (open strips), ``"seam"`` the seam of a closed strip,
        ``"pinch"`` a narrow rung where it meets the next part end to end, ``"gap"`` the edge of a
        run left out (where a thin tail is left out at an open strip's end, the part's new end is
        ``"end"``: the strip ends earlier there, at the same junction or fork).
    dropped : list of (a, b, narrowest, why)
        The quads left out (``a:b``), the narrowest rung there (mm) and why: ``"run"`` (narrower
        than the minimum), ``"unfit"`` (:func:`unfit_quads`) or ``"pinch"`` (a cut at rung ``a == b``,
        nothing left out).
    """
    n = len(Q2)
    outer = "seam" if closed else "end"
    unfit = np.zeros(n, bool) if unfit is None else np.asarray(unfit, bool)
    r = rung_widths(Q2)
    narrow = r < (min_width or 0.0) * (1 - 1e-9)
    counts = narrow.copy()
    if not closed:  # an open strip's tips may taper
        counts[:TIP_RUNGS] = False
        counts[n + 1 - TIP_RUNGS:] = False
    if not counts.any() and not unfit.any():
        return [(0, n, outer, outer)], []
    keep = ~unfit  # quads kept
    kind = {0: outer, n: outer}  # what each part boundary (a rung) is
    dropped = []
    for q in np.flatnonzero(unfit):
        kind[int(q)] = kind[int(q) + 1] = "gap"
        dropped.append((int(q), int(q) + 1, float(r[q:q + 2].min()), "unfit"))
    # Runs of narrow rungs (consecutive indices) that hold a rung that counts.
    idx = np.flatnonzero(narrow)
    breaks = np.flatnonzero(np.diff(idx) > 1)
    runs = [(int(idx[a]), int(idx[b])) for a, b in zip(np.r_[0, breaks + 1], np.r_[breaks, len(idx) - 1])
            ] if len(idx) else []
    runs = [(i, j) for i, j in runs if counts[i:j + 1].any()]
    tip = TIP_RUNGS - 1  # a part may end in this many quads under the minimum (TIP_RUNGS rungs)
    for i, j in runs:
        if i == 0 and j == n:  # narrow all along: nothing to keep
            keep[:] = False
            dropped.append((0, n, float(r.min()), "run"))
        elif i == 0:  # a thin tail at the start (or at a closed strip's seam): it keeps a tip
            e = max(j - tip, 0)
            keep[:e] = False
            # The part ends earlier where the strip ended (its junction's or fork's label goes
            # with it); a narrow seam is opened: its two ends are tips.
            kind[0], kind[e] = "gap", outer if outer == "end" else "gap"
            dropped.append((0, e, float(r[:j + 1].min()), "run" if e > 0 else "pinch"))
        elif j == n:
            e = min(i + tip, n)
            keep[e:] = False
            kind[n], kind[e] = "gap", outer if outer == "end" else "gap"
            dropped.append((e, n, float(r[i:].min()), "run" if e < n else "pinch"))
        elif j - i + 1 <= 2 * TIP_RUNGS - 1:  # a pinch: two parts meet at its middle, each tapering to it
            m = i + (j - i) // 2
            kind[m] = "pinch" if kind.get(m) != "gap" else "gap"
            dropped.append((m, m, float(r[i:j + 1].min()), "pinch"))
        else:  # a long waist: each side keeps a tip, the rest is left out
            keep[i + tip:j - tip] = False
            kind[i + tip] = kind[j - tip] = "gap"
            dropped.append((i + tip, j - tip, float(r[i:j + 1].min()), "run"))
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
