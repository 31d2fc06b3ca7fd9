"""An honest flattening report: what is cut against the quads, how much the paper must bend, and
where it cannot take the surface without stretching.

A strip is unfolded quad by quad with the exact lengths of its 3D quads' four sides and fold
diagonal (:mod:`geometry.strips.flatten`), so the unfolding's own error is 1e-14. What the laser cuts is
what ``strips.json`` holds, rounded: at 4 decimals of a millimetre a 0.06 mm side at a strip's tip
came out 0.16% off its quad (the Kitten). The report measures:

- **sides** (what is cut): each side of every flattened quad *as written* (rounded to
  :data:`WRITTEN_DECIMALS`) against the same side of the 3D quad as written.
- **diagonals** (how much the paper must bend): the fold diagonal keeps its length; the free one
  lies longer flat than folded by the quad's nonplanarity (``fold``), and the two triangles meet
  at the fold at an angle (``fold_angle_deg``): the crease the paper takes.
- **crossings the paper cannot take without stretching**: paper bends but keeps its lengths, so
  it lies on a surface only where the Gaussian curvature vanishes. Flattening a patch of side ``a``
  and curvature ``K`` changes its lengths by about ``K a**2 / 12`` (a geodesic disk of radius ``r``
  has circumference ``2 pi r (1 - K r**2 / 6)``); for a crossing cell, with ``a`` its shorter side,
  that is its integrated curvature (the angle defects of the mesh vertices inside it, which
  average out a scan's noise, Gauss-Bonnet) times ``short / long / 12``. Cells beyond
  :data:`STRETCH_THRESHOLD` are listed: there both strips' paper must stretch, wrinkle or open gaps.
"""
from __future__ import annotations

import numpy as np

from .quads import quad_triangles

__all__ = ["flattening_report", "angle_defects", "cell_strain", "WRITTEN_DECIMALS", "STRETCH_THRESHOLD", "SIDE_TOLERANCE"]

# Decimals of a millimetre that strips.json keeps of the quads and outlines (geometry.strips.export):
# 1 nm, so the shortest side a strip's tip has (about 0.01 mm) is written within 0.02%.
WRITTEN_DECIMALS = 6

# The bound on the sides: what is cut within 0.1% of the quads.
SIDE_TOLERANCE = 1e-3

# Paper (80-160 g/m2) takes about half a percent of strain in the weave's play before it must
# stretch, wrinkle or tear: a quad whose surface is longer than its paper by more is reported.
STRETCH_THRESHOLD = 5e-3


def angle_defects(V, F):
    """Integrated Gaussian curvature at every vertex: ``2 pi`` minus its angles, ``(n,)``.

    Boundary vertices get 0: their angle sum measures how the boundary turns, not the surface.
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    ang = np.zeros(F.shape)
    for c in range(3):
        u = V[F[:, (c + 1) % 3]] - V[F[:, c]]
        w = V[F[:, (c + 2) % 3]] - V[F[:, c]]
        ang[:, c] = np.arctan2(np.linalg.norm(np.cross(u, w), axis=1), (u * w).sum(axis=1))
    out = 2 * np.pi - np.bincount(F.ravel(), ang.ravel(), minlength=len(V))
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    key, counts = np.unique(E[:, 0] * len(V) + E[:, 1], return_counts=True)  # one integer per edge
    out[np.unique(np.stack([key // len(V), key % len(V)], 1)[counts == 1])] = 0.0
    return out


def cell_strain(V, F, st, frame, levels_s, levels_t, corners):
    """Estimated strain the paper needs to lie on the surface over each crossing cell.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    st : (m, 3, 2) float
        Strip-frame coordinates of the face corners.
    frame : geometry.strips.frame.StripFrame
    levels_s, levels_t : (Js,), (Kt,) float
        The v and h cut lines (starting at 0 for a closed family).
    corners : (n_v, n_h, 4, 3) float
        The cells' corner points (counter-clockwise from ``(j, k)``).

    Returns
    -------
    strain : (n_v, n_h) float
        ``|integrated K| * short / long / 12`` (see the module docstring).
    curvature : (n_v, n_h) float
        The integrated Gaussian curvature of each cell (radians).
    """
    F = np.asarray(F, np.int64)
    nv, nh = corners.shape[:2]
    vst = np.zeros((len(V), 2))
    vst[F.ravel()] = np.asarray(st, float).reshape(-1, 2)

    def cell_of(x, levels, periodic, n):
        if periodic:
            return (np.searchsorted(levels, np.mod(x, 1.0), side="right") - 1) % n
        return np.clip(np.searchsorted(levels, x, side="right") - 1, 0, n - 1)

    j = cell_of(vst[:, 0], np.asarray(levels_s, float), frame.periodic_s, nv)
    k = cell_of(vst[:, 1], np.asarray(levels_t, float), frame.periodic_t, nh)
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    K = np.bincount((j * nh + k)[used], angle_defects(V, F)[used], minlength=nv * nh).reshape(nv, nh)
    C = np.asarray(corners, float)
    a = 0.5 * (np.linalg.norm(C[..., 1, :] - C[..., 0, :], axis=-1) + np.linalg.norm(C[..., 2, :] - C[..., 3, :], axis=-1))
    b = 0.5 * (np.linalg.norm(C[..., 3, :] - C[..., 0, :], axis=-1) + np.linalg.norm(C[..., 2, :] - C[..., 1, :], axis=-1))
    ratio = np.minimum(a, b) / np.maximum(np.maximum(a, b), 1e-300)
    return np.abs(K) * ratio / 12.0, K


def _free_diagonal(diag02):
    """Corner pairs of each quad's free (non-fold) diagonal."""
    return np.where(diag02[:, None], [1, 3], [0, 2])


def _side_lengths(Q):
    return np.stack([np.linalg.norm(Q[:, j] - Q[:, i], axis=1) for i, j in ((0, 1), (1, 2), (2, 3), (3, 0))], axis=1)


def flattening_report(pieces, strain=None, *, decimals: int = WRITTEN_DECIMALS,
                      stretch: float = STRETCH_THRESHOLD, tol: float = SIDE_TOLERANCE):
    """What the flattened strips, as written, keep of their quads, and where paper must stretch.

    Parameters
    ----------
    pieces : list of Strip
        With ``quads3d (n, 4, 3)``, ``quads2d (n, 4, 2)``, ``diag02 (n,)``.
    strain : (n_v, n_h) float, optional
        :func:`cell_strain` of the crossing cells (cell ``j * n_h + k``); without it the stretched
        crossings are not reported.
    decimals : int
        The rounding of the written quads (millimetres).
    stretch : float
        Strain above which a crossing is one the paper cannot take without stretching.
    tol : float
        The sides' bound (``sides.within`` says whether it holds).

    Returns
    -------
    report : dict
        ``sides``: ``max``, ``p99`` (relative, written flat against written 3D, over the sides
        longer than a micrometre: a tip's corners coincide), ``within``, ``tolerance``;
        ``diagonals``: ``fold`` (free diagonal flat against its 3D chord, ``max``, ``p95``) and
        ``fold_angle_deg`` (``max``, ``p95``); ``stretched_crossings``: ``count``, ``share``,
        ``threshold``, ``strain_max``, ``strain_p95``, ``cells`` (up to 20, ``"v7/h3"``) and
        ``quads``: how many quads of the strips lie in them.
    """
    sides, diag_fold, angles = [], [], []
    for s in pieces:
        Q3, Q2, d02 = np.asarray(s.quads3d, float), np.asarray(s.quads2d, float), np.asarray(s.diag02, bool)
        l3 = _side_lengths(np.round(Q3, decimals))
        l2 = _side_lengths(np.round(Q2, decimals))
        real = l3 > 1e-3  # mm: a tip's coinciding corners are no side
        sides.append(np.abs(l2 - l3)[real] / l3[real])
        pair = _free_diagonal(d02)
        rows = np.arange(len(Q3))
        flat = np.linalg.norm(Q2[rows, pair[:, 1]] - Q2[rows, pair[:, 0]], axis=1)
        chord = np.linalg.norm(Q3[rows, pair[:, 1]] - Q3[rows, pair[:, 0]], axis=1)
        diag_fold.append(np.where(flat > 1e-3, (flat - chord) / np.maximum(flat, 1e-300), 0.0))
        T = quad_triangles(Q3, d02)
        n = np.cross(T[:, :, 1] - T[:, :, 0], T[:, :, 2] - T[:, :, 0])
        n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)
        angles.append(np.degrees(np.arccos(np.clip((n[:, 0] * n[:, 1]).sum(-1), -1.0, 1.0))))
    sides, diag_fold, angles = np.concatenate(sides), np.concatenate(diag_fold), np.concatenate(angles)

    def figs(x, q):
        return {"max": float(x.max()) if len(x) else 0.0, f"p{q}": float(np.percentile(x, q)) if len(x) else 0.0}

    worst = float(sides.max()) if len(sides) else 0.0
    out = {
        "sides": {**figs(sides, 99), "within": bool(worst <= tol), "tolerance": tol},
        "diagonals": {"fold": figs(diag_fold, 95), "fold_angle_deg": figs(angles, 95)},
        "note": "sides: |written flat - written 3D| / 3D of every quad side (what is cut against the quads); "
                "diagonals.fold: how much longer the free diagonal lies flat than folded, fold_angle_deg the "
                "angle at the fold (the paper's crease); stretched_crossings: crossing cells whose Gaussian "
                "curvature needs a strain above the threshold to lie on (|integrated K| short / long / 12)",
    }
    if strain is not None:
        nh = strain.shape[1]
        bad = np.flatnonzero(strain.ravel() > stretch)
        quads = sum(int(np.isin(s.quad_cell, bad).sum()) for s in pieces if s.quad_cell is not None)
        out["stretched_crossings"] = {
            "count": int(len(bad)), "share": float(len(bad) / strain.size), "threshold": stretch,
            "strain_max": float(strain.max()), "strain_p95": float(np.percentile(strain, 95)),
            "cells": [f"v{c // nh}/h{c % nh}" for c in bad[np.argsort(-strain.ravel()[bad])][:20]],
            "quads": quads}
    return out
