"""Sample objects built in code (no data files), in millimetres, counter-clockwise seen from outside.

Every object sits on the turntable frame's z axis (the axis of rotation), about 150 mm across with
its bounding-box centre near z = 60 mm, where the default rig aims.
"""
from __future__ import annotations

import numpy as np

from geometry.errors import InputError


def _grid_faces(nu: int, nv: int, wrap_v: bool) -> np.ndarray:
    """Quads of an ``nu x nv`` grid wrapped in u (and in v if ``wrap_v``), split into triangles."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv if wrap_v else nv - 1), indexing="ij")
    i2, j2 = (i + 1) % nu, (j + 1) % nv
    a, b, c, d = i * nv + j, i2 * nv + j, i2 * nv + j2, i * nv + j2
    return np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])


def torus(major: float = 50.0, minor: float = 22.0, nu: int = 160, nv: int = 64):
    """Torus of revolution about z, centred at the origin; outward-facing triangles."""
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    v = np.linspace(0, 2 * np.pi, nv, endpoint=False)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    rho = major + minor * np.cos(vv)
    V = np.stack([rho * np.cos(uu), rho * np.sin(uu), minor * np.sin(vv)], -1).reshape(-1, 3)
    return V, _grid_faces(nu, nv, wrap_v=True)


def revolution(profile_r, z_range, nu: int = 160, nv: int = 96):
    """Closed surface of revolution about z with radius ``profile_r(z)``, capped by a pole vertex at
    each end; outward-facing triangles."""
    z0, z1 = z_range
    # cosine spacing: denser rings near the poles, where the caps curve fastest
    s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, nv + 2))[1:-1]
    z = z0 + (z1 - z0) * s
    r = profile_r(z)
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    uu, zz = np.meshgrid(u, z, indexing="ij")
    rr = np.broadcast_to(r, uu.shape)
    ring = np.stack([rr * np.cos(uu), rr * np.sin(uu), zz], -1).reshape(-1, 3)  # index i * nv + j
    V = np.concatenate([ring, [[0, 0, z0], [0, 0, z1]]])
    bottom, top = len(ring), len(ring) + 1
    F = _grid_faces(nu, nv, wrap_v=False)
    # the grid's (u, z) orientation: a, b = next u, c = next u and z -> normal points outward
    i = np.arange(nu)
    i2 = (i + 1) % nu
    caps_b = np.stack([np.full(nu, bottom), i2 * nv, i * nv], 1)
    caps_t = np.stack([np.full(nu, top), i * nv + nv - 1, i2 * nv + nv - 1], 1)
    return V, np.concatenate([F, caps_b, caps_t])


def _vase_profile(z):
    # a bulb, a waist and a lip, rounded at both ends so the caps close smoothly
    t = (z - 0.0) / 130.0
    r = 38 + 17 * np.sin(np.pi * t * 1.25) - 9 * np.sin(np.pi * t * 2.6)
    ends = np.sqrt(np.clip(1 - (2 * t - 1) ** 16, 0, 1))  # flat-ish caps
    return np.maximum(r * ends, 0.0)


def _rot_x(deg):
    a = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


SAMPLE_NAMES = ("ring", "vase", "dome")


def sample_object(name: str = "ring", *, resolution: float = 1.0):
    """A closed test object.

    Parameters
    ----------
    name : {"ring", "vase", "dome"}
        ``ring``: a torus (genus 1, 144 mm across) tilted 30 degrees so that a turntable scan sees
        its top, its hole and part of its underside; ``vase``: a closed vase of revolution (genus 0,
        130 mm tall, about 110 mm wide); ``dome``: a squat closed dome (genus 0, 150 mm wide).
    resolution : float
        Multiplies the number of vertices along each parameter direction.

    Returns
    -------
    V : (n, 3) float64
        Vertices in mm, turntable frame.
    F : (m, 3) int64
        Outward-facing triangles.
    """
    k = float(resolution)
    if name == "ring":
        V, F = torus(50.0, 22.0, nu=max(int(160 * k), 12), nv=max(int(64 * k), 8))
        V = V @ _rot_x(30.0).T
    elif name == "vase":
        V, F = revolution(_vase_profile, (0.0, 130.0), nu=max(int(160 * k), 12), nv=max(int(96 * k), 8))
    elif name == "dome":
        V, F = revolution(lambda z: 75.0 * np.sqrt(np.clip(1 - (z / 70.0) ** 2, 0, 1)), (0.0, 70.0),
                          nu=max(int(160 * k), 12), nv=max(int(64 * k), 8))
    else:
        raise InputError(f"unknown sample object {name!r}", hint=f"choose one of {', '.join(SAMPLE_NAMES)}")
    lo, hi = V.min(0), V.max(0)
    centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2 - 60.0])
    return V - centre, F.astype(np.int64)
