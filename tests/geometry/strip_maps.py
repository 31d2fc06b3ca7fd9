"""Conformal maps known in closed form, for the strips tests (no conformal solver involved).

- a rectangle bent isometrically onto a cylinder: ``phi = x + i y`` (the flat coordinates);
- a flat annulus ``r < |z| < R``: ``phi = log z``, period ``2 pi i`` (the circles close);
- a torus of revolution: ``phi = theta + i psi(phi)``, ``psi = int r / (R + r cos) d(phi)``, periods
  ``2 pi`` and ``2 pi i r / sqrt(R^2 - r^2)``.

Each map is given per face corner on the mesh cut open along the parameter seams, as the conformal
core delivers it.
"""
from __future__ import annotations

import numpy as np

from geometry.conformal_result import ConformalMap
from tests.geometry.meshes import _uniform_meridian, param_grid


def _unwrap(S, F, periodic_u, periodic_v):
    X = S[F].copy()
    for ax, per in ((0, periodic_u), (1, periodic_v)):
        if per:
            X[:, :, ax] += np.round(X[:, :1, ax] - X[:, :, ax])
    return X


def bent_rectangle_map(a=2.0, b=1.0, nu=60, nv=30, radius=None, rng=None):
    """The ``a x b`` rectangle bent onto a cylinder of ``radius`` (default: half a turn)."""
    S, F = param_grid(nu, nv, rng=rng)
    x, y = S[:, 0] * a, S[:, 1] * b
    radius = a / np.pi if radius is None else radius
    th = x / radius
    V = np.stack([radius * np.sin(th), y, radius * (1 - np.cos(th))], axis=1)
    kv = nv + 1
    corners = np.array([0, nu * kv, nu * kv + nv, nv], dtype=np.int64)
    return ConformalMap("quad", V, F, (x + 1j * y)[F], corners=corners), radius


def bent_point(x, y, a=2.0, radius=None):
    """Where the flat point ``(x, y)`` lands on the bent rectangle."""
    radius = a / np.pi if radius is None else radius
    th = np.asarray(x) / radius
    return np.stack([radius * np.sin(th), np.asarray(y) + 0 * th, radius * (1 - np.cos(th))], axis=-1)


def flat_annulus_map(r=1.0, R=3.0, nu=90, nv=24, rng=None):
    """Flat annulus with ``phi = log z``: one period ``2 pi i``."""
    S, F = param_grid(nu, nv, periodic_u=True, rng=rng)
    F = F[:, ::-1].copy()  # counter-clockwise seen from +z
    theta = 2 * np.pi * S[:, 0]
    rho = r * np.exp(S[:, 1] * np.log(R / r))
    V = np.stack([rho * np.cos(theta), rho * np.sin(theta), np.zeros(len(S))], axis=1)
    X = _unwrap(S, F, True, False)
    uv = X[:, :, 1] * np.log(R / r) + 1j * 2 * np.pi * X[:, :, 0]
    return ConformalMap("annulus", V, F, uv, periods=np.array([2j * np.pi]))


def torus_map(R=3.0, r=1.0, nu=90, nv=36, rng=None):
    """Torus of revolution with its conformal coordinates and both periods."""
    S, F = param_grid(nu, nv, periodic_u=True, periodic_v=True, rng=rng)
    th = 2 * np.pi * S[:, 0]
    # Jittered nodes of the first row have t < 0: wrap them (the meridian map clamps outside [0, 1)).
    phi = _uniform_meridian(np.mod(S[:, 1], 1.0), R, r)
    V = np.stack([(R + r * np.cos(phi)) * np.cos(th), (R + r * np.cos(phi)) * np.sin(th), r * np.sin(phi)], axis=1)
    X = _unwrap(S, F, True, True)
    c = 2 * np.pi * r / np.sqrt(R * R - r * r)
    uv = 2 * np.pi * X[:, :, 0] + 1j * c * X[:, :, 1]
    return ConformalMap("torus", V, F, uv, periods=np.array([2 * np.pi, 1j * c]))


def torus_angles(P, R=3.0):
    """``(theta, phi)`` of points on the torus of revolution."""
    theta = np.arctan2(P[:, 1], P[:, 0])
    rho = np.hypot(P[:, 0], P[:, 1])
    phi = np.arctan2(P[:, 2], rho - R)
    return theta, phi
