"""Cut lines of the two strip families on a conformally mapped mesh.

The horizontal family ("h") is cut along leaves of the horizontal foliation, the vertical family
("v") along leaves of the vertical one. Both are level sets of the conformal coordinates, read in a
*strip frame* adapted to the periods of the map::

    phi = origin + s * e1 + t * e2

The h cut lines are the levels ``t = const`` (leaves along ``e1``), the v cut lines the levels
``s = const`` (leaves along ``e2``):

- quad (no period): ``e1`` is the rectangle side nearest the real axis, ``e2 = i e1``; both families
  run from boundary to boundary, their outermost cut lines are the rectangle's sides.
- annulus / punctured sphere (one period ``P``): the family along ``P`` is closed (``e1 = P`` or
  ``e2 = P``, so the closed coordinate has period 1), the other runs between the two boundaries.
- torus (two periods): ``e1, e2`` are the reduced lattice basis (the most nearly orthogonal one), so
  ``s`` and ``t`` both have period 1 and every leaf of both families closes after one turn. When the
  lattice is rectangular (a torus of revolution) the families are exactly the horizontal and
  vertical foliations; otherwise the second family follows the other lattice direction and crosses
  the first at the angle of the lattice (reported), because the vertical leaves of such a torus never
  close.

Because ``s`` and ``t`` change by integers across the cut graph, a point of the surface has one
label ``(s mod 1, t mod 1)``: leaves are joined across the cut by that label, not broken there.

Level spacing: equal conformal steps give strips of unequal physical width, because a conformal map
scales lengths by its conformal factor ``exp(lambda)``. :func:`place_levels` spaces the cut lines by the
*mean physical width* of the band between them instead: the density ``w(t) = (area of the band at t)
/ (length of its leaf * dt)`` is integrated across the family and split into equal parts.

Even widths are not always possible: a strip is a chain of flat quads spanning its width, so where
the surface bends across it (the tip of a nose, a neck) a strip of width ``w`` stands ``k w**2 / 8``
off the surface. :func:`sag_density` gives the density of cut lines that keeps every strip within a
tolerance, and :func:`capped_density` the mean-width density raised to it where it is needed: even
widths wherever the surface allows them, narrower strips where it bends.

The estimate fails where a strip is as wide as the surface is round (a neck, an ear, a body on a
thin handle, which a conformal map shrinks to a small disk of enormous conformal factor): there
``k w**2 / 8`` grows without bound while the true sag cannot exceed the size of the feature, and
narrowing by it starves the wrong strips. :func:`chord_sag_table` measures instead how far the
surface stands off the rungs of every candidate strip on a grid of surface points, and
:func:`minimax_levels` places the cut lines by a greedy cover: each strip as wide as its measured
sag allows, no wider than a width cap, the tolerance raised to the smallest the count can keep.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .conformal_result import ConformalMap
from .errors import InputError

__all__ = ["StripFrame", "strip_frame", "st_coordinates", "width_density", "place_levels",
           "estimated_widths", "reduce_lattice", "face_curvature", "shape_operator", "across_curvature",
           "sag_density", "capped_density", "chord_sag_table", "sag_reach", "minimax_levels"]


@dataclass(frozen=True)
class StripFrame:
    """The affine frame in the conformal plane in which both strip families are level sets.

    Attributes
    ----------
    origin, e1, e2 : complex
        ``phi = origin + s e1 + t e2``. The sign of ``e2`` makes ``(s, t)`` keep the mesh's
        orientation (faces counter-clockwise in the ``(s, t)`` plane), whatever the map's.
    periodic_s, periodic_t : bool
        Whether ``s`` (``t``) has period 1 on the surface.
    s_range, t_range : (2,) float
        The bounded extent of ``s`` (``t``): the boundary or the rectangle's sides. ``(0, 1)`` for
        periodic coordinates.
    """

    origin: complex
    e1: complex
    e2: complex
    periodic_s: bool
    periodic_t: bool
    s_range: tuple
    t_range: tuple

    @property
    def crossing_angle_deg(self) -> float:
        """Angle between the two families' leaves, in degrees (90 for orthogonal families)."""
        return float(abs(np.degrees(np.angle(self.e2 / self.e1))))


def reduce_lattice(w1: complex, w2: complex):
    """Gauss-reduce a lattice basis: ``|w1| <= |w2|`` and ``|Re(w2 / w1)| <= 1/2``."""
    w1, w2 = complex(w1), complex(w2)
    if abs(w1) < 1e-300 or abs(w2) < 1e-300:
        raise InputError("the conformal map has a zero period")
    for _ in range(200):
        if abs(w2) < abs(w1):
            w1, w2 = w2, w1
        m = round((w2 / w1).real)
        if m == 0:
            break
        w2 = w2 - m * w1
    if abs(w2) < abs(w1):
        w1, w2 = w2, w1
    return w1, w2


def _corner_uv(cmap: ConformalMap, vertex: int) -> complex:
    f, c = np.nonzero(cmap.F == vertex)
    if len(f) == 0:
        raise InputError(f"corner vertex {vertex} is in no face")
    return complex(cmap.uv[f[0], c[0]])


def _orientation_sign(cmap: ConformalMap) -> float:
    """+1 if the map keeps the mesh orientation (most uv triangles counter-clockwise), else -1."""
    z = cmap.uv
    a = ((z[:, 1] - z[:, 0]).conjugate() * (z[:, 2] - z[:, 0])).imag
    return 1.0 if np.sum(a > 0) >= np.sum(a < 0) else -1.0


def _to_st(z, origin, e1, e2):
    d = np.asarray(z) - origin
    det = (np.conj(e1) * e2).imag
    s = (np.conj(d) * e2).imag / det
    t = (np.conj(e1) * d).imag / det
    return s, t


def strip_frame(cmap: ConformalMap) -> StripFrame:
    """Choose the strip frame of a conformal map (see the module docstring).

    Parameters
    ----------
    cmap : ConformalMap

    Returns
    -------
    frame : StripFrame

    Raises
    ------
    InputError
        For maps with more than two periods (higher genus): no frame makes their leaves close;
        :func:`geometry.strip_set.build_strips` sends those to :mod:`geometry.strips_genus`.
    """
    periods = np.asarray(cmap.periods, dtype=complex).ravel()
    periods = periods[np.abs(periods) > 1e-12 * max(1.0, float(np.abs(cmap.uv).max()))]
    sign = _orientation_sign(cmap)
    if len(periods) == 0:
        if cmap.corners is not None and len(cmap.corners) == 4:
            c = np.array([_corner_uv(cmap, int(k)) for k in cmap.corners])
            d1, d2 = c[1] - c[0], c[2] - c[1]
            d = d1 if abs(d1.real) >= abs(d1.imag) else d2
        else:
            c = cmap.uv.ravel()
            d = 1 + 0j
        e1 = d / abs(d)
        if e1.real < 0:
            e1 = -e1
        e2 = 1j * e1 * sign
        s, t = _to_st(c, 0j, e1, e2)
        return StripFrame(0j, e1, e2, False, False, (float(s.min()), float(s.max())),
                          (float(t.min()), float(t.max())))
    if len(periods) == 1:
        P = complex(periods[0])
        if abs(P.real) >= abs(P.imag):  # the horizontal leaves close
            e1 = P if P.real > 0 else -P
            e2 = 1j * e1 / abs(e1) * sign
            ps, pt = True, False
        else:  # the vertical leaves close
            e2 = P if P.imag > 0 else -P
            e1 = -1j * e2 / abs(e2)
            e2 = e2 * sign
            ps, pt = False, True
        s, t = _to_st(cmap.uv.ravel(), 0j, e1, e2)
        from .topology import boundary_loops
        loops = boundary_loops(cmap.F)
        bounded = t if ps else s
        if len(loops) >= 2:
            # The value of the bounded coordinate on each boundary loop (a straight line of the
            # cylinder image): the median over its vertices' corners.
            vals = []
            for loop in loops[:2]:
                mask = np.isin(cmap.F.ravel(), loop)
                vals.append(float(np.median(bounded[mask])))
            lo, hi = sorted(vals)
        else:
            lo, hi = float(bounded.min()), float(bounded.max())
        rng = (lo, hi)
        return StripFrame(0j, e1, e2, ps, pt, (0.0, 1.0) if ps else rng, rng if ps else (0.0, 1.0))
    if len(periods) == 2:
        w1, w2 = reduce_lattice(periods[0], periods[1])
        # e1: the basis vector nearer the real axis (horizontal leaves), e2 the other one.
        def off_real(w):
            a = abs(np.angle(w)) % np.pi
            return min(a, np.pi - a)
        if off_real(w2) < off_real(w1):
            w1, w2 = w2, w1
        e1 = w1 if w1.real >= 0 else -w1
        e2 = (w2 if (np.conj(e1) * w2).imag > 0 else -w2) * sign
        return StripFrame(0j, e1, e2, True, True, (0.0, 1.0), (0.0, 1.0))
    raise InputError(
        f"strips for a map with {len(periods)} periods ({cmap.case}) are not supported: the leaves of a "
        "higher-genus form do not close and need tracing through the zeros",
        hint="use a genus-0 or genus-1 surface, or cut the surface into an annulus or a disk with corners")


def st_coordinates(cmap: ConformalMap, frame: StripFrame) -> np.ndarray:
    """Strip-frame coordinates of every face corner.

    Returns
    -------
    st : (m, 3, 2) float
        ``st[f, c] = (s, t)`` of corner ``c`` of face ``f``.
    """
    s, t = _to_st(cmap.uv, frame.origin, frame.e1, frame.e2)
    return np.stack([s, t], axis=-1)


def _face_areas(V, F):
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)


def width_density(V, F, st, frame: StripFrame, axis: int, bins: int = 256, power: float = 1.0):
    """Mean physical width per unit of one strip coordinate, as a histogram.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    st : (m, 3, 2) float
        From :func:`st_coordinates`.
    frame : StripFrame
    axis : int
        1 for the h family (its strips lie between levels of ``t``), 0 for the v family (``s``).
    bins : int
    power : float
        Which mean of the width along each leaf to use: 1, the length-weighted mean (area /
        length); larger values weigh the widest parts more (``inf``: the widest point).

    Returns
    -------
    edges : (bins + 1,) float
        Bin edges over the coordinate's range (one period if periodic).
    w : (bins,) float
        Physical width of a band of unit coordinate height, averaged along the band (length units
        of ``V``): band area / (leaf length * coordinate height).
    """
    periodic = frame.periodic_t if axis == 1 else frame.periodic_s
    lo, hi = frame.t_range if axis == 1 else frame.s_range
    along = frame.e1 if axis == 1 else frame.e2
    det = abs((np.conj(frame.e1) * frame.e2).imag)
    x = st[:, :, 0], st[:, :, 1]
    ds1 = x[0][:, 1] - x[0][:, 0]
    dt1 = x[1][:, 1] - x[1][:, 0]
    ds2 = x[0][:, 2] - x[0][:, 0]
    dt2 = x[1][:, 2] - x[1][:, 0]
    area_st = 0.5 * np.abs(ds1 * dt2 - ds2 * dt1)
    area3 = _face_areas(V, F)
    # Conformal factor exp(lambda) of each face: physical length / conformal length.
    scale = np.sqrt(area3 / np.maximum(area_st * det, 1e-300))
    leaf = area_st * abs(along) * scale  # leaf length times coordinate height, per face
    c = st[:, :, axis].mean(axis=1)
    if periodic:
        c = np.mod(c - lo, hi - lo) + lo
    edges = np.linspace(lo, hi, bins + 1)
    idx = np.clip(((c - lo) / (hi - lo) * bins).astype(np.int64), 0, bins - 1)
    L = np.bincount(idx, leaf, bins)
    ok = L > 0
    if not ok.any():
        raise InputError("the conformal map has no area: all faces are degenerate in the conformal image")
    wf = scale * det / abs(along)  # each face's physical width per unit of the coordinate
    if np.isinf(power):
        M = np.zeros(bins)
        np.maximum.at(M, idx, wf)
    else:
        # Normalised to the largest width so high powers stay finite.
        top = float(wf.max()) if wf.max() > 0 else 1.0
        M = (np.bincount(idx, leaf * (wf / top) ** power, bins) / np.maximum(L, 1e-300)) ** (1.0 / power) * top
    centers = 0.5 * (edges[1:] + edges[:-1])
    w = np.interp(centers, centers[ok], M[ok])  # empty bins take their neighbours' width
    return edges, w


def place_levels(lo: float, hi: float, n: int, periodic: bool, edges=None, w=None):
    """Positions of the cut lines of one family.

    Parameters
    ----------
    lo, hi : float
        The coordinate's range (one period if ``periodic``).
    n : int
        Number of strips.
    periodic : bool
        Closed strips: ``n`` cut lines in ``[lo, hi)``, the first at ``lo``; otherwise ``n + 1``
        lines from ``lo`` to ``hi`` (the outermost on the boundary).
    edges, w : arrays, optional
        Width density from :func:`width_density`. Without it, the levels are evenly spaced in the
        conformal coordinate (the paper's slicing).

    Returns
    -------
    levels : (n,) or (n + 1,) float, increasing
    """
    if n < 1:
        raise InputError(f"the number of strips must be at least 1, got {n}")
    k = np.arange(n + 1) / n
    if w is None:
        levels = lo + (hi - lo) * k
    else:
        W = np.concatenate([[0.0], np.cumsum(w * np.diff(edges))])
        levels = np.interp(k * W[-1], W, edges)
        levels[0], levels[-1] = lo, hi
    if periodic:
        levels = levels[:-1]
    return levels


def estimated_widths(levels, periodic: bool, period: float, edges, w):
    """Mean physical width of each strip between consecutive levels, from the width density.

    Returns
    -------
    widths : (n,) float
    """
    W = np.concatenate([[0.0], np.cumsum(w * np.diff(edges))])
    lo = edges[0]

    def cum(x):
        x = np.asarray(x, float)
        if periodic:
            turns = np.floor((x - lo) / period)
            return turns * W[-1] + np.interp(x - turns * period, edges, W)
        return np.interp(x, edges, W)

    lv = np.asarray(levels, float)
    if periodic:
        lv = np.concatenate([lv, [lv[0] + period]])
    return np.diff(cum(lv))


def face_curvature(V, F):
    """A smooth estimate of the largest normal curvature at each face, ``(m,)`` (1 / length).

    The change of the vertex normals along each edge over its length, the largest of the three
    edges, averaged over the neighbouring faces twice (one noisy triangle of a scan should not
    decide where the cut lines go).
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    fi = F.ravel()
    vn = np.stack([np.bincount(fi, np.repeat(fn[:, d], 3), minlength=len(V)) for d in range(3)], axis=1)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
    k = np.zeros(len(F))
    for a, b in ((0, 1), (1, 2), (2, 0)):
        dn = np.linalg.norm(vn[F[:, a]] - vn[F[:, b]], axis=1)
        dx = np.linalg.norm(V[F[:, a]] - V[F[:, b]], axis=1)
        k = np.maximum(k, dn / np.maximum(dx, 1e-300))
    count = np.bincount(F.ravel(), minlength=len(V)).astype(float)
    for _ in range(2):
        kv = np.bincount(F.ravel(), np.repeat(k, 3), minlength=len(V)) / np.maximum(count, 1)
        k = kv[F].mean(axis=1)
    return k


def _vertex_normals(V, F):
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    fi = F.ravel()
    vn = np.stack([np.bincount(fi, np.repeat(fn[:, d], 3), minlength=len(V)) for d in range(3)], axis=1)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


def shape_operator(V, F, smooth: int = 2):
    """The shape operator of each face as a 3D tensor, ``(m, 3, 3)`` (1 / length).

    Fitted (least squares, symmetric) to the change of the area-weighted vertex normals along the
    face's three edges, then averaged over the neighbouring faces ``smooth`` times: averaging the
    tensor cancels the noise of a jittered or scanned mesh, where averaging ``|k|`` would only
    accumulate it. ``u @ S @ u`` is the normal curvature in the unit tangent direction ``u``.
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    vn = _vertex_normals(V, F)
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    n = np.cross(e1, e2)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    t1 = e1 / np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-300)
    t2 = np.cross(n, t1)
    sxx = sxy = syy = sxp = syp = sxq = syq = 0.0
    for i, j in ((0, 1), (1, 2), (2, 0)):
        E = V[F[:, j]] - V[F[:, i]]
        D = vn[F[:, j]] - vn[F[:, i]]
        x, y = (E * t1).sum(1), (E * t2).sum(1)
        p, q = (D * t1).sum(1), (D * t2).sum(1)
        sxx, sxy, syy = sxx + x * x, sxy + x * y, syy + y * y
        sxp, syp, sxq, syq = sxp + x * p, syp + y * p, sxq + x * q, syq + y * q
    # Normal equations of S (x, y) = (p, q), S = [[s11, s12], [s12, s22]], over the three edges.
    A = np.zeros((len(F), 3, 3))
    A[:, 0, 0], A[:, 0, 1], A[:, 1, 0] = sxx, sxy, sxy
    A[:, 1, 1], A[:, 1, 2], A[:, 2, 1], A[:, 2, 2] = sxx + syy, sxy, sxy, syy
    A += 1e-12 * (sxx + syy)[:, None, None] * np.eye(3)
    rhs = np.stack([sxp, syp + sxq, syq], axis=1)
    s11, s12, s22 = np.linalg.solve(A, rhs[:, :, None])[:, :, 0].T
    B = np.stack([t1, t2], axis=1)  # (m, 2, 3)
    S2 = np.stack([np.stack([s11, s12], 1), np.stack([s12, s22], 1)], 1)
    S = np.matmul(np.matmul(B.transpose(0, 2, 1), S2), B).reshape(-1, 9)
    count = np.maximum(np.bincount(F.ravel(), minlength=len(V)).astype(float), 1)
    for _ in range(smooth):
        Sv = np.stack([np.bincount(F.ravel(), np.repeat(S[:, d], 3), minlength=len(V)) for d in range(9)], 1)
        S = (Sv / count[:, None])[F].mean(axis=1)
    return S.reshape(-1, 3, 3)


def across_curvature(V, F, st, axis: int, smooth: int = 2, S=None):
    """Normal curvature across one family's leaves and the gradient of its coordinate, per face.

    A strip is a chain of flat quads spanning its width, so it can follow the surface along its
    length but not across it: where the surface bends across the strip by the normal curvature
    ``k`` in that direction, a strip of physical width ``w`` stands ``k w**2 / 8`` off it.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    st : (m, 3, 2) float
        From :func:`st_coordinates`.
    axis : int
        1 for the h family (across its leaves is the gradient of ``t``), 0 for the v family.
    smooth : int
        Passes of averaging (see :func:`shape_operator`).
    S : (m, 3, 3) float, optional
        :func:`shape_operator` of the mesh, if already computed (then ``smooth`` is not used).

    Returns
    -------
    k : (m,) float
        ``|II(u, u)|`` for ``u`` the unit gradient of the coordinate (1 / length).
    grad : (m,) float
        ``|grad coordinate|`` (coordinate units per length): a band of coordinate height ``dt`` is
        ``dt / grad`` wide.
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    c = st[:, :, axis]
    d1, d2 = c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]
    g11, g12, g22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    det = np.maximum(g11 * g22 - g12 ** 2, 1e-300)
    a = (g22 * d1 - g12 * d2) / det
    b = (g11 * d2 - g12 * d1) / det
    g = a[:, None] * e1 + b[:, None] * e2
    grad = np.linalg.norm(g, axis=1)
    u = g / np.maximum(grad, 1e-300)[:, None]
    if S is None:
        S = shape_operator(V, F, smooth)
    k = np.abs((np.matmul(S, u[:, :, None])[:, :, 0] * u).sum(axis=1))
    return k, grad


def sag_density(V, F, st, frame: StripFrame, axis: int, tol: float, bins: int = 256, S=None):
    """Strips per unit of one coordinate needed so no strip stands more than ``tol`` off the surface.

    A strip between levels ``t`` and ``t + dt`` is ``dt / grad`` wide; across it the surface bends
    by ``k`` (:func:`across_curvature`), so its quads sag by ``k dt**2 / (8 grad**2)``. The band
    at ``t`` needs ``dt <= sqrt(8 tol / M(t))`` with ``M(t)`` the largest ``k / grad**2`` along its
    leaf: a density of ``sqrt(M / (8 tol))`` strips per unit. It is widened by a running maximum
    over half a strip, since a strip takes the worst of the band it spans.

    ``S``: :func:`shape_operator` of the mesh, if already computed.

    Returns
    -------
    edges : (bins + 1,) float
    rho : (bins,) float
        Strips per unit coordinate; its integral is the fewest strips that keep the sag within
        ``tol`` (estimated).
    """
    periodic = frame.periodic_t if axis == 1 else frame.periodic_s
    lo, hi = frame.t_range if axis == 1 else frame.s_range
    k, grad = across_curvature(V, F, st, axis, S=S)
    c = st[:, :, axis].mean(axis=1)
    if periodic:
        c = np.mod(c - lo, hi - lo) + lo
    idx = np.clip(((c - lo) / (hi - lo) * bins).astype(np.int64), 0, bins - 1)
    M = np.zeros(bins)
    np.maximum.at(M, idx, k / np.maximum(grad, 1e-300) ** 2)
    rho = np.sqrt(M / (8.0 * tol))
    # A strip spans 1 / rho; spread each bin's need over half that on either side.
    reach = np.ceil(0.5 * bins / np.maximum(rho * (hi - lo), 1e-300))
    i = np.arange(bins)
    dist = np.abs(i[:, None] - i[None, :])
    if periodic:
        dist = np.minimum(dist, bins - dist)
    out = np.where(dist <= reach[:, None], rho[:, None], 0.0).max(axis=0)
    return np.linspace(lo, hi, bins + 1), out


def capped_density(n: int, edges, w, rho, reach: float = 0.8):
    """The level density that evens out mean widths where the sag allows it.

    ``max(c * w, rho)`` with ``c`` chosen so the density integrates to ``n`` strips: strips keep even
    mean widths (density proportional to the width density ``w``, as :func:`place_levels` uses it)
    except where the surface bends so much across them that they must be narrower (``rho``, from
    :func:`sag_density`). When ``rho`` alone needs more than ``n`` strips, the tolerance
    cannot be met: ``rho`` is scaled down to need ``reach * n`` (a tolerance larger by
    ``(needed / (reach n))**2``), so the worst bands are narrowed most and the rest keeps even widths.

    Returns
    -------
    density : (bins,) float
    needed : float
        The integral of ``rho`` as given: the fewest strips that keep the sag within its tolerance.
    capped : float
        Fraction of the coordinate's range where ``rho`` decides.
    """
    dx = np.diff(edges)
    needed = float(np.sum(rho * dx))
    if needed > n:
        # The tolerance cannot be met: relax it (rho scales as 1 / sqrt(tolerance)) until the
        # narrowed strips take ``reach`` of the count, so the sag still goes where it is worst
        # without starving the rest of the surface.
        rho = rho * (reach * n / needed)
    W = float(np.sum(w * dx))
    lo_c, hi_c = 0.0, n / max(W, 1e-300)
    for _ in range(60):
        mid = 0.5 * (lo_c + hi_c)
        if np.sum(np.maximum(mid * w, rho) * dx) > n:
            hi_c = mid
        else:
            lo_c = mid
    d = np.maximum(lo_c * w, rho)
    return d, needed, float(np.sum(dx[rho > lo_c * w]) / np.sum(dx))



def chord_sag_table(P, periodic: bool, lengths):
    """Measured sag of every strip of a family on a grid of surface points, by start and length.

    Parameters
    ----------
    P : (m, N, 3) float
        ``m`` curves across the family's leaves (each at one value of the other coordinate),
        sampled at ``N`` evenly spaced levels of the family's coordinate (periodic: ``N`` levels of
        one period; bounded: ``N = bins + 1`` levels from one end to the other).
    periodic : bool
    lengths : (L,) int
        Strip lengths in grid steps, increasing.

    Returns
    -------
    sag : (L, bins) float
        ``sag[l, a]``: the greatest distance of the curves from their chords between levels ``a``
        and ``a + lengths[l]`` (clipped at the end of a bounded range), made non-decreasing in the
        length. A strip's flat quads span its width along such chords (its rungs), so this is how
        far they stand off the surface across the strip: measured, not estimated from curvature,
        and right where a strip is as wide as the surface is round (a neck, an ear), where the
        estimate ``k w**2 / 8`` fails.
    """
    P = np.asarray(P, np.float32)
    m, N = P.shape[:2]
    bins = N if periodic else N - 1
    a = np.arange(bins)
    out = np.zeros((len(lengths), bins))
    for li, L in enumerate(lengths):
        L = int(L)
        if L < 2:
            continue
        K = min(L - 1, 5)
        b = a + min(L, bins) if periodic else np.minimum(a + L, bins)
        inner = np.rint(a[:, None] + (b - a)[:, None] * np.arange(1, K + 1) / (K + 1)).astype(np.int64)
        if periodic:
            b, inner = b % N, inner % N
        A = P[:, a]  # (m, bins, 3)
        d = P[:, b] - A
        dd = np.maximum((d * d).sum(-1), 1e-30)  # (m, bins)
        r = P[:, inner] - A[:, :, None]  # (m, bins, K, 3)
        along = (r * d[:, :, None]).sum(-1)
        # Distance from the chord's line (the inner points of a strip project inside its rung).
        d2 = (r * r).sum(-1) - along * along / dd[:, :, None]
        out[li] = np.sqrt(np.maximum(d2.max(axis=(0, 2)), 0.0))
    return np.maximum.accumulate(out, axis=0)


def sag_reach(table, lengths, tol: float):
    """The longest strip from each grid level whose measured sag stays within ``tol``.

    Parameters
    ----------
    table : (L, bins) float
        From :func:`chord_sag_table`.
    lengths : (L,) int
    tol : float

    Returns
    -------
    reach : (bins,) float
        In grid steps, at least ``lengths[0]``; interpolated by the sag between listed lengths;
        ``bins`` (no limit) where even the longest listed strip stays within ``tol``.
    """
    lengths = np.asarray(lengths, float)
    bins = table.shape[1]
    idx = np.arange(bins)
    last = np.clip((table <= tol).sum(axis=0) - 1, 0, len(lengths) - 1)
    nxt = np.minimum(last + 1, len(lengths) - 1)
    # Interpolated in the square root of the sag, which grows about as the square of the length.
    s0, s1 = np.sqrt(table[last, idx]), np.sqrt(table[nxt, idx])
    q = np.sqrt(tol)
    frac = np.where((nxt > last) & (s1 > s0), np.clip((q - s0) / np.maximum(s1 - s0, 1e-300), 0, 1), 0.0)
    reach = lengths[last] + frac * (lengths[nxt] - lengths[last])
    # Within tol at every listed length: as long as the width allows.
    return np.where(table[-1, idx] <= tol, float(bins), reach)


def _greedy(reach, cum, n_max, periodic, x0, width):
    """Greedy covers of the grid from the starts ``x0`` (grid units): each strip as long as the sag
    (``reach``) and the width cap allow. Returns the cut points ``(S, n_max + 2)`` (NaN past the
    end) and the number of strips of each cover (``n_max + 1``: more were needed)."""
    bins = len(reach)
    total = cum[-1]
    knots = np.arange(bins + 1, dtype=float)
    S = len(x0)
    end = x0 + bins if periodic else np.full(S, float(bins))
    cuts = np.full((S, n_max + 2), np.nan)
    cuts[:, 0] = x0
    x = x0.astype(float).copy()
    count = np.zeros(S, np.int64)
    for k in range(1, n_max + 2):
        live = x < end - 1e-9
        if not live.any():
            break
        fl = np.floor(x + 1e-9)
        i = fl.astype(np.int64)
        i = i % bins if periodic else np.minimum(i, bins - 1)
        # A strip from inside step i is part of the strip from the step's start: it may end where
        # that one does.
        y = np.maximum(fl + np.maximum(reach[i], 1.0), x + 1e-3)
        if width is not None:
            turns = np.floor(x / bins) if periodic else np.zeros(S)
            c = np.interp(x - turns * bins, knots, cum) + turns * total + width
            t2 = np.floor(c / total) if periodic else np.zeros(S)
            c2 = c - t2 * total if periodic else np.minimum(c, total)
            y = np.minimum(y, t2 * bins + np.interp(c2, cum, knots))
        y = np.minimum(np.maximum(y, x + 1e-6), end)
        x = np.where(live, y, x)
        cuts[live, k] = y[live]
        count += live
    return cuts, count


def _relax(cuts, reach, cum, periodic, width, passes: int = 30):
    """Even out a greedy cover: move each inner cut toward the width midpoint of its neighbours.

    The greedy makes every strip as long as allowed and leaves the slack in one sliver before
    each narrow region. Each cut in turn goes to the point halving the mean physical width of its
    two strips, or as far toward it as both strips still meet the sag (``reach``) and the width
    cap; repeated, the slack spreads over the strips whose sag leaves room.
    """
    bins = len(reach)
    knots = np.arange(bins + 1, dtype=float)
    total = cum[-1]
    c = np.asarray(cuts, float).copy()

    def W(x):
        t = np.floor(x / bins) if periodic else 0.0
        return np.interp(x - t * bins, knots, cum) + t * total

    def X(w):
        t = np.floor(w / total) if periodic else 0.0
        return np.interp(w - t * total, cum, knots) + t * bins

    def ok(a, b):
        fl = np.floor(a + 1e-9)
        i = int(fl) % bins if periodic else min(int(fl), bins - 1)
        return b - fl <= max(reach[i], 1.0) + 1e-9 and W(b) - W(a) <= width * (1 + 1e-9) + 1e-12

    for p in range(passes):
        moved = 0.0
        inner = range(1, len(c) - 1)
        for k in (inner if p % 2 == 0 else reversed(inner)):  # sweeps both ways
            a, x, b = c[k - 1], c[k], c[k + 1]
            target = X(0.5 * (W(a) + W(b)))
            lo_, hi_ = 0.0, 1.0  # fraction of the way toward the target
            if ok(a, target) and ok(target, b):
                lo_ = 1.0
            else:
                for _ in range(8):
                    mid = 0.5 * (lo_ + hi_)
                    y = x + mid * (target - x)
                    if ok(a, y) and ok(y, b):
                        lo_ = mid
                    else:
                        hi_ = mid
            y = x + lo_ * (target - x)
            moved = max(moved, abs(y - x))
            c[k] = y
        if moved < 1e-3:
            break
    return c


def smallest_feasible(feasible, lo: float, hi: float, steps: int) -> float:
    """Bisection: the smallest value in ``[lo, hi]`` (to ``(hi - lo) / 2**steps``) where
    ``feasible`` holds, for a ``feasible`` that holds at ``hi`` and stays true above where it
    starts to."""
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return hi


def minimax_levels(table, lengths, knots, cum, n: int, periodic: bool, tol: float, starts: int = 8):
    """Cut lines of one family: strips within ``tol`` of the surface, then as even as possible.

    Greedy cover of the family's range by strips as wide as the measured sag allows
    (:func:`sag_reach`) and no wider than a width cap; the cap is the smallest that needs no more
    than ``n`` strips. When ``n`` strips cannot keep every strip within ``tol``, the tolerance is
    raised to the smallest one they can keep (the minimax sag on the grid). Greedy covering from a
    start is optimal for a sag that grows with the strip; a periodic family tries ``starts`` starts.

    Parameters
    ----------
    table, lengths
        From :func:`chord_sag_table`, on the grid of levels ``knots``.
    knots : (bins + 1,) float
        The grid's levels, increasing (periodic: the last is the first plus the period).
    cum : (bins + 1,) float
        The mean physical width from ``knots[0]`` to each knot (:func:`width_density`, integrated).
    n : int
    periodic : bool
    tol : float
        Length units of the mesh.

    Returns
    -------
    levels : (n,) or (n + 1,) float
        Increasing; a periodic family's first cut line may lie anywhere in its period.
    info : dict
        ``strips_needed`` (the fewest strips within ``tol`` on the grid), ``tolerance_used`` (length
        units), ``narrowed_fraction`` (share of the range where the sag, not the width cap, ends
        a strip).
    """
    bins = table.shape[1]
    x0 = np.arange(starts) * bins / starts if periodic else np.zeros(1)

    def best(sig, width, n_max):
        reach = sag_reach(table, lengths, sig)
        cuts, count = _greedy(reach, cum, n_max, periodic, x0, width)
        k = int(np.argmin(count))
        return (cuts[k, :count[k] + 1] if count[k] <= n_max else None), reach

    cover, _ = best(tol, None, bins + 1)
    needed = len(cover) - 1 if cover is not None else bins + 1
    sig = tol
    if needed > n:
        sig = smallest_feasible(lambda x: best(x, None, n)[0] is not None,
                                tol, max(float(table.max()), tol) * 1.001, 24)
    # The smallest width cap with no more than n strips at that tolerance.
    width = smallest_feasible(lambda w: best(sig, w, n)[0] is not None, 0.0, float(cum[-1]), 30)
    cuts, reach = best(sig, width, n)
    cuts = _relax(cuts, reach, cum, periodic, width)
    while len(cuts) - 1 < n:  # fewer strips than asked: halve the widest
        k = int(np.argmax(np.diff(cuts)))
        cuts = np.insert(cuts, k + 1, 0.5 * (cuts[k] + cuts[k + 1]))
    fl = np.floor(cuts[:-1] + 1e-9)
    by_sag = float(np.sum(np.where(cuts[1:] - fl >= reach[fl.astype(np.int64) % bins] - 1e-3, np.diff(cuts), 0.0)))
    grid = np.arange(bins + 1, dtype=float)
    if periodic:
        period = knots[-1] - knots[0]
        x = np.mod(cuts[:-1], bins)
        levels = np.sort((np.interp(x, grid, knots) - knots[0]) % period) + knots[0]
    else:
        levels = np.interp(cuts, grid, knots)
        levels[0], levels[-1] = knots[0], knots[-1]
    return levels, {"strips_needed": int(needed), "tolerance_used": float(sig),
                    "narrowed_fraction": by_sag / float(cuts[-1] - cuts[0])}
