"""What flat rungs allow: how many strips of a closed family any placement of cut lines needs.

A strip is a chain of planar quads spanning it from one cut line (leaf) to the other, so every rung
(the flat chord across the strip along a leaf of the other family) must stay near the surface.
Where the surface is round across a strip, the rung sags into it by about ``w^2 / (8 R)``. That is
a property of the surface and the foliation, not of where the strip builder puts the cut lines:
this module measures it on a grid of surface points and covers the family's period with as few
strips as the sag allows. It tells whether a target (for example every quad within 1% of the
bounding-box diagonal at 24 strips) can be reached at all by placing cut lines.
"""
from __future__ import annotations

import numpy as np

from ..conformal_result import ConformalMap
from ..errors import InputError
from ..mesh_distance import MeshDistance
from .crossings import locate_crossings
from .frame import st_coordinates, strip_frame
from .measured_levels import smallest_feasible

_RUNG_FRACTIONS = np.array([0.25, 0.5, 0.75])


def rung_sag_bound(cmap: ConformalMap, n: int, *, family: str = "h", tol: float = 0.01,
                   along: int = 256, across: int = 768, starts: int = 12) -> dict:
    """Bracket the smallest rung sag that ``n`` strips of one closed family can keep.

    On a grid of ``along`` points along the leaves by ``across`` cut-line levels over the
    family's period, the sag of a strip between levels ``a`` and ``a + L`` is the largest
    distance to the mesh of the points at 1/4, 1/2 and 3/4 of its rungs (all ``along`` of them).
    Assuming the sag of a narrower strip inside a wider one is no larger, a greedy cover of the
    period (each strip as wide as the sag allows) from the best of ``starts`` starting levels uses
    at most one strip more than the best placement on the grid (a greedy cover of a circle from
    any point does).

    Parameters
    ----------
    cmap : ConformalMap
        A map of a torus (both families closed).
    n : int
        Strips in the family.
    family : {"h", "v"}
        The family whose cut lines are placed (``h``: levels of ``t``, rungs along ``s``).
    tol : float
        Sag tolerance as a fraction of the bounding-box diagonal, for ``strips_needed``.
    along, across, starts : int
        Grid size and greedy starts.

    Returns
    -------
    dict
        ``strips_needed_greedy`` (greedy count at ``tol``), ``strips_needed_at_least`` (one
        fewer: no placement on the grid needs fewer), and, as fractions of the diagonal,
        ``sag_at_n_reached`` (the greedy placement of ``n`` strips keeps this) and
        ``sag_at_n_at_least`` (no placement of ``n`` strips keeps less), plus the inputs.

    Raises
    ------
    InputError
        If the map is not of a torus, or the arguments make no sense.
    """
    if family not in ("h", "v"):
        raise InputError(f"family must be 'h' or 'v', not {family!r}")
    if n < 1 or along < 2 or across < 2 * n or starts < 1 or not tol > 0:
        raise InputError("need n >= 1, along >= 2, across >= 2 n, starts >= 1 and tol > 0")
    V, F = np.asarray(cmap.V, float), np.asarray(cmap.F, np.int64)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    frame = strip_frame(cmap)
    if not (frame.periodic_s and frame.periodic_t):
        raise InputError("the rung bound needs a map of a torus (both strip families closed)")
    st = st_coordinates(cmap, frame)
    leaves, levels = np.arange(along) / along, np.arange(across) / across
    if family == "h":      # h cut lines are levels of t, their rungs run along s
        g = locate_crossings(V, F, st, frame, leaves, levels)
        grid = g.points[g.pid]                   # (along, across, 3)
    else:                  # v cut lines are levels of s, their rungs run along t
        g = locate_crossings(V, F, st, frame, levels, leaves)
        grid = g.points[g.pid].transpose(1, 0, 2)
    surface = MeshDistance(V, F)
    rows: dict = {}   # level a -> prefix maximum of the sag of strips [a, a + L], L = 1, 2, ...

    def reach(a, sigma):
        """The widest strip (in grid steps) starting at level ``a`` whose rungs all sag <= sigma."""
        a %= across
        row = rows.get(a, np.zeros(0))
        while len(row) < across - 1 and (not len(row) or row[-1] <= sigma):
            # the next batch of widths at once: one distance query for all their rung points
            L = np.arange(len(row) + 1, min(across - 1, len(row) + max(4, len(row) // 4)) + 1)
            A = grid[:, a]                                   # (along, 3)
            B = grid[:, (a + L) % across]                    # (along, widths, 3)
            pts = A[:, None, None] + _RUNG_FRACTIONS[None, None, :, None] * (B - A[:, None])[:, :, None]
            d = surface(pts.reshape(-1, 3)).reshape(len(A), len(L), -1).max(axis=(0, 2))
            row = np.maximum.accumulate(np.concatenate([row, d]))
            rows[a] = row
        return max(1, int(np.searchsorted(row, sigma, side="right")))

    def greedy_count(sigma, cap):
        best = cap + 1
        for x0 in range(0, across, max(1, across // starts)):
            pos, k = x0, 0
            while pos < x0 + across and k <= cap:
                pos, k = pos + reach(pos, sigma), k + 1
            best = min(best, k)
        return best

    def smallest_sag(limit, lo, hi, steps=14):
        """Smallest sag (fraction of the diagonal) at which the greedy cover needs <= limit."""
        def fits(sag):
            return greedy_count(sag * diag, limit) <= limit

        while not fits(hi):
            lo, hi = hi, 2 * hi
        return smallest_feasible(fits, lo, hi, steps)

    needed = greedy_count(tol * diag, 10 * n + 10)
    reached = smallest_sag(n, 0.0, tol)
    at_least = smallest_sag(n + 1, 0.0, reached)
    return {"family": family, "strips": int(n), "tolerance_rel_diagonal": float(tol),
            "strips_needed_greedy": int(needed), "strips_needed_at_least": int(needed - 1),
            "sag_at_n_reached": round(reached, 5), "sag_at_n_at_least": round(at_least, 5),
            "grid": [int(along), int(across)], "starts": int(starts)}
