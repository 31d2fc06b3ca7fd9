"""The strip frame of a conformal map, in which both families' cut lines are levels.

Cut lines of the two strip families on a conformally mapped mesh.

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
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..conformal_result import ConformalMap
from ..errors import InputError

__all__ = ["StripFrame", "strip_frame", "st_coordinates", "reduce_lattice"]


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
        :func:`geometry.strips.build.build_strips` sends those to :mod:`geometry.strips.tracing`.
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
        from ..topology import boundary_loops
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
