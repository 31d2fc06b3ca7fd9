"""The double covering of a bordered surface: two copies glued along the boundary.

The second copy has reversed orientation, so the double is a closed orientable surface of genus
``2g + b - 1`` with an orientation-reversing symmetry (the swap of the copies) that fixes the
boundary. Interior edges with both ends on the boundary are split first: otherwise both copies
share that edge and it becomes non-manifold (shared notes).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .topology import edge_topology

__all__ = ["split_boundary_chords", "DoubleCover", "double_cover"]


def split_boundary_chords(V, F):
    """Split every interior edge whose two ends are both on the boundary at its midpoint.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int

    Returns
    -------
    V : (n', 3) float
        The input's vertices first, then the midpoints.
    F : (m', 3) int
        Each split face becomes two, keeping its orientation.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    while True:
        E, FE, counts = edge_topology(F)
        on_b = np.zeros(len(V), bool)
        on_b[E[counts == 1].reshape(-1)] = True
        chord = (counts == 2) & on_b[E[:, 0]] & on_b[E[:, 1]]
        if not chord.any():
            return V, F
        # One chord per face per pass: a face may hold two or three.
        side_is_chord = chord[FE]
        first_side = np.where(side_is_chord.any(1), np.argmax(side_is_chord, axis=1), -1)
        picked = np.zeros(len(E), bool)
        fs = np.flatnonzero(first_side >= 0)
        picked[FE[fs, first_side[fs]]] = True
        # An edge is split only if both its faces picked it (else it waits for the next pass).
        votes = np.zeros(len(E), np.int64)
        np.add.at(votes, FE[fs, first_side[fs]], 1)
        split = picked & (votes == 2)
        if not split.any():  # faces disagree everywhere: split one edge to make progress
            split[np.flatnonzero(picked)[0]] = True
        ids = np.flatnonzero(split)
        mid = np.full(len(E), -1, np.int64)
        mid[ids] = len(V) + np.arange(len(ids))
        V = np.concatenate([V, 0.5 * (V[E[ids, 0]] + V[E[ids, 1]])])
        side = np.where(split[FE], 1, 0)
        has = side.any(1)
        # The split side of each affected face (if two sides were picked by votes, take one now).
        k = np.argmax(side, axis=1)
        f = np.flatnonzero(has)
        k = k[f]
        a = F[f, k]
        b = F[f, (k + 1) % 3]
        c = F[f, (k + 2) % 3]
        mvert = mid[FE[f, k]]
        keep = F[~has]
        F = np.concatenate([keep, np.stack([a, mvert, c], 1), np.stack([mvert, b, c], 1)])


@dataclass(frozen=True)
class DoubleCover:
    """A bordered mesh and its double.

    Attributes
    ----------
    V, F : the double, vertices ``0 .. n-1`` and faces ``0 .. m-1`` being the original copy.
    n, m : size of the original copy.
    mirror : (N,) int
        The swap of the copies on vertices (boundary vertices fixed).
    """

    V: np.ndarray
    F: np.ndarray
    n: int
    m: int
    mirror: np.ndarray


def double_cover(V, F) -> DoubleCover:
    """Glue a mirrored copy of a bordered mesh along its boundary.

    The mesh must have no interior edge with both ends on the boundary
    (:func:`split_boundary_chords`).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n, m = len(V), len(F)
    E, _, counts = edge_topology(F)
    on_b = np.zeros(n, bool)
    on_b[E[counts == 1].reshape(-1)] = True
    inner = np.flatnonzero(~on_b)
    copy = np.arange(n)
    copy[inner] = n + np.arange(len(inner))
    V2 = np.concatenate([V, V[inner]])
    F2 = np.concatenate([F, copy[F][:, ::-1]])
    mirror = np.concatenate([copy, inner])  # vertex i <-> copy[i]
    return DoubleCover(V=V2, F=F2, n=n, m=m, mirror=mirror)
