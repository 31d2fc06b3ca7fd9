"""What the strips pipeline does instead when a placement of cut lines cannot be used.

A placement of cut lines (:func:`geometry.strips.measured_levels.sag_levels`, :func:`geometry.strips.levels.place_levels`)
can come out unusable on shapes it was not tuned on: levels that do not increase, fall outside the
family's range, or leave a few strips far wider than even widths would (the measured placement on
the Bimba bust once left h strips 8.4 times as wide as even mean widths would, and quads 11% of the
diagonal off the surface: five faces of its ear, crushed in the conformal image, had drawn half its
sag grid into one point, and the grid passed the rest as flat). A strip may also be wide and sound
where the surface is flat (the Bimba's h strip on the flat base of the bust, 2.6 times as wide as
even widths, stands 1% of the diagonal off it): a wide strip is a hole only when it stands off the
surface, which is measured when the placement's sag can be (``sag_check``). The operator asked for
strips, not for an error: this module checks a placement and, when it is unusable, gives the
even-mean-width placement instead, with a sentence saying what was done, for ``report.json`` and
the console.
"""
from __future__ import annotations

import numpy as np

from .levels import estimated_widths, place_levels

__all__ = ["placement_problem", "guarded_levels", "WIDE_FACTOR"]

# A placed strip wider on average than this many times the widest strip of the even-mean-width
# placement is no narrowing for the sag any more, but likely a hole in the placement: on the Kitten
# the measured placement's widest strip is 1.6 (h) and 1.2 (v) times the even placement's, on the
# Bimba (before its sag grid left out crushed faces) 8.4 and 9.1 times. With ``sag_check`` such a
# strip is measured instead of refused.
WIDE_FACTOR = 2.5


def placement_problem(levels, lo: float, hi: float, periodic: bool, n: int):
    """Why a family's cut lines cannot be used, or None when they can.

    Parameters
    ----------
    levels : (k,) float
    lo, hi : float
        The family's range (one period when ``periodic``).
    periodic : bool
    n : int
        The number of strips: ``n`` cut lines when periodic, ``n + 1`` otherwise.

    Returns
    -------
    problem : str or None
    """
    lv = np.asarray(levels, float)
    want = n if periodic else n + 1
    if lv.shape != (want,):
        return f"{len(lv)} cut lines for {n} strips"
    if not np.all(np.isfinite(lv)):
        return "cut lines that are not numbers"
    if np.any(np.diff(lv) <= 0):
        return "cut lines out of order"
    eps = 1e-9 * max(abs(hi - lo), 1.0)
    if lv[0] < lo - eps or (lv[-1] >= hi - eps if periodic else lv[-1] > hi + eps):
        return "cut lines outside the surface"
    return None


def guarded_levels(chosen, lo: float, hi: float, periodic: bool, n: int, dens, what: str,
                   sag_check=None, sag_tol: float | None = None):
    """The placement ``chosen`` if usable, else the even-mean-width placement and why.

    Parameters
    ----------
    chosen : (k,) float
        The cut lines a placement gave.
    lo, hi, periodic, n
        As for :func:`placement_problem`.
    dens : tuple of (bins + 1,) and (bins,) float
        The family's mean-width density (:func:`geometry.strips.levels.width_density`).
    what : str
        The placement's name, for the note (``"measured placement"``).
    sag_check : callable, optional
        ``sag_check(which) -> (q,) float``: the measured sag of the strips ``which`` (indices into
        the strips between consecutive cut lines of ``chosen``;
        :func:`geometry.strips.measured_levels.strip_sags`). A strip more than ``WIDE_FACTOR``
        times as wide as even widths is then kept if it stands no more than ``sag_tol`` off the
        surface (length units): wide because the surface is flat there, not a hole.
    sag_tol : float, optional
        Length units of the mesh.

    Returns
    -------
    levels : (k,) float
    note : str or None
        None when ``chosen`` was kept; otherwise what was done instead, and why.
    """
    even = place_levels(lo, hi, n, periodic, *dens)
    problem = placement_problem(chosen, lo, hi, periodic, n)
    if problem is None:
        w_even = estimated_widths(even, periodic, hi - lo, *dens)
        w_chosen = estimated_widths(np.asarray(chosen, float), periodic, hi - lo, *dens)
        ratio = float(w_chosen.max() / max(w_even.max(), 1e-300))
        if ratio <= WIDE_FACTOR:
            return np.asarray(chosen, float), None
        problem = (f"its widest strip came out {ratio:.1f} times as wide as with even mean widths "
                   f"(more than {WIDE_FACTOR:g})")
        if sag_check is not None and sag_tol is not None:
            wide = np.nonzero(w_chosen > WIDE_FACTOR * w_even.max())[0]
            sag = float(np.max(sag_check(wide)))
            if sag <= sag_tol:
                return np.asarray(chosen, float), None
            problem += f" and stands {sag:.3g} off the surface (more than {sag_tol:.3g})"
    return even, f"{what} not used ({problem}): cut lines placed for even mean widths instead"
