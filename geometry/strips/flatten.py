"""Isometric unfolding of a quad chain into the plane.

A strip is a chain of quads ``Q[0], Q[1], ...`` whose corners are ordered ``p0, p1, p2, p3``:
``p0 -> p1`` along one long side of the strip, ``p3 -> p2`` along the other, ``p0 p3`` the rung the
quad shares with the previous quad (its ``p1 p2``). Each quad is folded along its shorter diagonal
into two triangles, and the triangles are laid in the plane with their exact 3D edge lengths, quad
after quad, each attached to the previous one at the shared rung. So the four sides and the fold
diagonal of every quad keep their lengths exactly; the other diagonal changes by as much as the
quad is not planar (that is the flatten error reported).

2D points are complex numbers inside this module. The strip comes out counter-clockwise
(``p0, p1, p2, p3`` turn left) with its first rung on the y axis and the strip running toward +x.
"""
from __future__ import annotations

import numpy as np

from .flatten_report import WRITTEN_DECIMALS
from .quads import fold_diagonal

__all__ = ["flatten_chain", "flatten_quads_local", "flatten_error", "strip_outline", "split_overlapping"]


def _place_right(A, B, a, b):
    """The point ``C`` right of the directed line ``A -> B`` with ``|AC| = a`` and ``|BC| = b``."""
    d = np.abs(B - A)
    dd = np.maximum(d, 1e-300)
    x = (a * a - b * b + d * d) / (2 * dd)
    h = np.sqrt(np.maximum(a * a - x * x, 0.0))
    u = (B - A) / dd
    return A + u * x - 1j * u * h


def flatten_quads_local(Q, diag02=None):
    """Lay each quad in the plane on its own, first rung on the y axis.

    Parameters
    ----------
    Q : (n, 4, 3) float
    diag02 : (n,) bool, optional
        The fold diagonal (default: the shorter one, :func:`geometry.strips.quads.fold_diagonal`).

    Returns
    -------
    Z : (n, 4) complex
        ``Z[:, 0] = 0`` and ``Z[:, 3] = i |p3 - p0|``; the other two corners to the right (+x).
    """
    Q = np.asarray(Q, float)
    if diag02 is None:
        diag02 = fold_diagonal(Q)

    def L(i, j):
        return np.linalg.norm(Q[:, i] - Q[:, j], axis=1)

    n = len(Q)
    Z = np.zeros((n, 4), complex)
    np_err = np.seterr(over="ignore", invalid="ignore")  # tip quads are laid apart below
    Z[:, 3] = 1j * L(0, 3)
    # Fold 0-2: triangles (p0, p2, p3) then (p0, p1, p2).
    z2 = _place_right(Z[:, 0], Z[:, 3], L(0, 2), L(3, 2))
    z1 = _place_right(Z[:, 0], z2, L(0, 1), L(2, 1))
    # Fold 1-3: triangles (p0, p1, p3) then (p1, p2, p3).
    w1 = _place_right(Z[:, 0], Z[:, 3], L(0, 1), L(3, 1))
    w2 = _place_right(w1, Z[:, 3], L(1, 2), L(3, 2))
    Z[:, 1] = np.where(diag02, z1, w1)
    Z[:, 2] = np.where(diag02, z2, w2)
    # A quad whose first rung is a point (the tip of a strip that starts in a triangle, e.g. a cap
    # at a zero) has no rung to lay on the y axis: it is the triangle (p0, p1, p2), laid with p2 up
    # the y axis and p1 to the right of it.
    size = np.maximum(np.maximum(L(0, 1), L(0, 2)), 1e-300)
    tip = L(0, 3) <= 1e-12 * size
    if tip.any():
        t2 = 1j * L(0, 2)[tip]
        Z[tip, 2] = t2
        Z[tip, 1] = _place_right(np.zeros(int(tip.sum()), complex), t2, L(0, 1)[tip], L(2, 1)[tip])
        Z[tip, 3] = 0
    # A quad that is a triangle with two equal corners (a fan at a boundary or a zero): the two
    # corners coincide exactly (placing one on the other through a square root leaves it 1e-9 off).
    for i, j in ((3, 2), (0, 1), (1, 2)):
        same = L(i, j) <= 1e-12 * size
        Z[same, j] = Z[same, i]
    np.seterr(**np_err)
    return Z


def flatten_chain(Q, diag02=None):
    """Unfold a quad chain (one strip) into the plane.

    Parameters
    ----------
    Q : (n, 4, 3) float
        The strip's quads in order along it (see the module docstring for the corner order).
    diag02 : (n,) bool, optional

    Returns
    -------
    Q2 : (n, 4, 2) float
        The flattened quads, corners in the same order; consecutive quads share their rung exactly.
    """
    Z = flatten_quads_local(Q, diag02)
    # Quad q+1's first rung (0, i w) goes onto quad q's last rung (Z1, Z2): z -> a z + b.
    end = Z[:, 2] - Z[:, 1]
    r = end / np.maximum(np.abs(end), 1e-300) / 1j
    r = np.where(np.abs(end) > 0, r, 1.0)
    a = np.concatenate([[1.0 + 0j], np.cumprod(r[:-1])])
    a = a / np.abs(a)
    b = np.concatenate([[0j], np.cumsum(a[:-1] * Z[:-1, 1])])
    W = a[:, None] * Z + b[:, None]
    return np.stack([W.real, W.imag], axis=-1)


def flatten_error(Q3, Q2):
    """Relative length errors of the flattening.

    Returns
    -------
    sides : (n,) float
        Largest relative error of the four sides of each quad.
    all6 : (n,) float
        Largest relative error over the four sides and both diagonals (the unfolded diagonal
        carries the quad's nonplanarity).
    """
    pairs = [(0, 1), (1, 2), (2, 3), (3, 0), (0, 2), (1, 3)]
    l3 = [np.linalg.norm(Q3[:, i] - Q3[:, j], axis=1) for i, j in pairs]
    # An edge of length zero (a quad that is a triangle, at a strip's tip) is measured against
    # the quad's size: rounding leaves it 1e-15 long, which is no error of the unfolding.
    floor = 1e-9 * np.maximum(np.max(l3, axis=0), 1e-300)
    errs = []
    for (i, j), a in zip(pairs, l3):
        l2 = np.linalg.norm(Q2[:, i] - Q2[:, j], axis=1)
        errs.append(np.abs(l2 - a) / np.maximum(a, floor))
    errs = np.stack(errs, axis=1)
    return errs[:, :4].max(axis=1), errs.max(axis=1)


def strip_outline(Q2):
    """The outline of a flattened strip: one counter-clockwise polygon, no repeated first point.

    Parameters
    ----------
    Q2 : (n, 4, 2) float

    Returns
    -------
    outline : (k, 2) float
        Side ``p0 -> p1`` of every quad, then side ``p2 -> p3`` back (consecutive duplicate points,
        e.g. where a strip narrows to a point at a corner, removed).
    """
    a = np.concatenate([Q2[:1, 0], Q2[:, 1]])
    b = np.concatenate([Q2[:1, 3], Q2[:, 2]])[::-1]
    pts = np.concatenate([a, b])
    scale = max(float(np.ptp(pts, axis=0).max()), 1e-300)
    keep = np.linalg.norm(pts - np.roll(pts, 1, axis=0), axis=1) > 1e-12 * scale
    pts = pts[keep] if keep.any() else pts[:1]
    x, y = pts[:, 0], pts[:, 1]
    if np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0:  # only for pathological folds
        pts = pts[::-1]
    return pts


def _is_simple(Q2, clearance=0.0, shifted=True):
    """Whether the outline of ``Q2`` as written (rounded as ``strips.json`` rounds it; with
    ``shifted``, moved to its own lowest corner first, as a piece is written) is a simple polygon,
    with nothing closer than ``clearance`` to meet under the cut."""
    from shapely.geometry import Polygon
    if shifted:
        Q2 = Q2 - Q2.reshape(-1, 2).min(axis=0)
    out = np.round(strip_outline(Q2), WRITTEN_DECIMALS)
    if len(out) < 3:
        return False
    poly = Polygon(out)
    if not (poly.is_valid and poly.exterior.is_simple and poly.area > 0):
        return False
    if clearance > 0:
        # Parts of the outline closer than the clearance would merge under the cut (kerf): a strip
        # whose ends nearly meet encloses a hole once grown by half the clearance.
        grown = poly.buffer(0.5 * clearance, join_style="mitre")
        if getattr(grown, "geom_type", "") != "Polygon" or len(grown.interiors) > 0:
            return False
    return True


def _longest_simple(Q2, start, ends, clearance, at_origin):
    """The last of ``ends`` (ascending, all after ``start``) whose piece ``Q2[start:end]`` is simple,
    or None when not even the first is. Binary search (once two quads overlap, every longer piece
    holding both overlaps too), its answer checked."""
    shifted = not (at_origin and start == 0)
    if not len(ends) or not _is_simple(Q2[start:ends[0]], clearance, shifted):
        return None
    lo, hi = 0, len(ends)  # ends[lo] simple; ends[hi:] not known simple
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if _is_simple(Q2[start:ends[mid]], clearance, shifted):
            lo = mid
        else:
            hi = mid
    return int(ends[lo])


def split_overlapping(Q2, clearance: float = 0.0, allowed=None, at_origin: bool = True):
    """Where a flattened strip would lie on (or within ``clearance`` of) itself, split it into pieces.

    Parameters
    ----------
    Q2 : (n, 4, 2) float
    clearance : float
        Parts of the outline closer than this count as touching (e.g. a flat ring cut open, whose
        two ends meet again in the plane).
    allowed : (k,) int, optional
        Quad indices where a piece should start (e.g. the first quads of crossing cells, so no
        crossing is cut through); default: any. Where no allowed cut gives a simple piece (a band
        with no allowed cut inside it, or a cell whose quads overlap each other), the piece is cut
        at any quad instead.
    at_origin : bool
        The first piece is written where it lies (the strip's first rung on the y axis); the
        others, and with False all, are written moved to their own lowest corner: each piece is
        checked as it will be written.

    Returns
    -------
    cuts : list of int
        Quad indices where a new piece starts (empty: the strip is one simple polygon). Each piece
        is the longest prefix of the rest, ending at an allowed cut, whose outline as written is a
        simple polygon. A piece is left overlapping only where a single quad's outline is not
        simple (no cut can mend that; :mod:`geometry.strips.contract` refuses it).
    """
    n = len(Q2)
    every = np.arange(1, n + 1)
    ends = every if allowed is None else np.unique(np.append(np.asarray(allowed, np.int64), n))
    ends = ends[(ends > 0) & (ends <= n)]
    cuts = []
    start = 0
    while start < n:
        if _is_simple(Q2[start:], clearance, not (at_origin and start == 0)):
            break
        end = _longest_simple(Q2, start, ends[(ends > start) & (ends < n)], clearance, at_origin)
        if end is None and allowed is not None:  # no allowed cut holds: cut inside a cell
            end = _longest_simple(Q2, start, every[(every > start) & (every < n)], clearance, at_origin)
        if end is None:  # not even the next quad alone is simple: nothing to cut
            end = start + 1
            if end >= n:
                break
        cuts.append(int(end))
        start = int(end)
    return cuts
