"""Genus-1 shapes no strip parameter was tuned on, built analytically for the strips' contract tests.

Each is a closed tube swept around a closed path in the xy plane: ``path(phi)`` a superellipse
(a ring, a stadium, a rounded rectangle), the cross-section ``profile(theta)`` a superellipse of
its own, optionally with bumps. Vertices on a periodic (nu x nv) grid; faces counter-clockwise seen
from outside. Units: as given (mm once scaled).
"""
from __future__ import annotations

import numpy as np


def _superellipse(t, a, b, p):
    """Points of ``|x/a|^p + |y/b|^p = 1`` at angles ``t`` (p = 2: an ellipse)."""
    c, s = np.cos(t), np.sin(t)
    return a * np.sign(c) * np.abs(c) ** (2.0 / p), b * np.sign(s) * np.abs(s) ** (2.0 / p)


def swept_tube(path=(3.0, 3.0, 2.0), profile=(1.0, 1.0, 2.0), bumps=(0, 0.0, 0, 0.0), twist=0.0, nu=160, nv=48):
    """A closed tube (genus 1) swept around a superellipse path.

    Parameters
    ----------
    path : (a, b, p)
        The path's half-axes and exponent (a circle of radius a: ``(a, a, 2)``).
    profile : (c, d, q)
        The cross-section's half-width (in the plane, away from the path) and half-height (along z)
        and exponent.
    bumps : (k_phi, amp_phi, k_theta, amp_theta)
        The cross-section scaled by ``(1 + amp_phi cos(k_phi phi)) (1 + amp_theta cos(k_theta theta))``.
    twist : float
        Half-turns the cross-section rotates by around the path (a whole number; odd ones only for
        a section symmetric under a half turn). A twisted tube's lattice is not rectangular: its
        leaves of one family do not close, and the strips cross at the lattice's angle.
    nu, nv : int
        Grid points along the path and around the cross-section.

    Returns
    -------
    V : (nu * nv, 3) float
    F : (2 nu nv, 3) int
    """
    a, b, p = path
    c, d, q = profile
    phi = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    theta = np.linspace(0, 2 * np.pi, nv, endpoint=False)
    x, y = _superellipse(phi, a, b, p)
    # The path's outward normal in the plane (from the tangent by central differences, periodic).
    tx, ty = np.roll(x, -1) - np.roll(x, 1), np.roll(y, -1) - np.roll(y, 1)
    nx, ny = ty, -tx
    norm = np.hypot(nx, ny)
    nx, ny = nx / norm, ny / norm
    px, pz = _superellipse(theta, c, d, q)
    k1, a1, k2, a2 = bumps
    scale = (1 + a1 * np.cos(k1 * phi))[:, None] * (1 + a2 * np.cos(k2 * theta))[None, :]
    rot = np.pi * twist * phi[:, None] / (2 * np.pi)
    out = (px[None, :] * np.cos(rot) - pz[None, :] * np.sin(rot)) * scale
    up = (px[None, :] * np.sin(rot) + pz[None, :] * np.cos(rot)) * scale
    V = np.stack([x[:, None] + nx[:, None] * out, y[:, None] + ny[:, None] * out, up], -1)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    v00 = i * nv + j
    v10 = ((i + 1) % nu) * nv + j
    v01 = i * nv + (j + 1) % nv
    v11 = ((i + 1) % nu) * nv + (j + 1) % nv
    F = np.concatenate([np.stack([v00, v10, v11], -1).reshape(-1, 3), np.stack([v00, v11, v01], -1).reshape(-1, 3)])
    V = V.reshape(-1, 3)
    # Faces counter-clockwise seen from outside: the first face's normal points away from the path.
    f = F[0]
    n = np.cross(V[f[1]] - V[f[0]], V[f[2]] - V[f[0]])
    centre = np.array([x[0], y[0], 0.0])
    if np.dot(n, V[f].mean(axis=0) - centre) < 0:
        F = F[:, ::-1]
    return V, F.astype(np.int64)


#: The shapes: a torus with a bumpy cross-section and bumps along it, a flattened (washer-like)
#: ring, a stadium-shaped bracket with a rounded-square section, a rounded-rectangle frame, a flat
#: band with a half twist and a bracket whose section turns once around it (skewed lattices).
SHAPES = {
    "bumpy_torus": dict(path=(3.0, 3.0, 2.0), profile=(1.0, 1.0, 2.0), bumps=(5, 0.15, 3, 0.2)),
    "flat_ring": dict(path=(3.0, 3.0, 2.0), profile=(1.2, 0.35, 2.0)),
    "stadium_bracket": dict(path=(4.0, 2.0, 4.0), profile=(0.8, 0.5, 4.0), nu=200),
    "frame": dict(path=(3.5, 2.5, 6.0), profile=(0.6, 0.6, 3.0), nu=240, nv=40),
    "twisted_band": dict(path=(3.0, 3.0, 2.0), profile=(1.0, 0.3, 2.0), twist=1.0),
    "twisted_bracket": dict(path=(4.0, 2.5, 4.0), profile=(0.9, 0.45, 4.0), bumps=(3, 0.1, 0, 0.0), twist=2.0,
                            nu=200),
}


def shape(name):
    """``(V, F)`` of one of :data:`SHAPES`."""
    return swept_tube(**SHAPES[name])
