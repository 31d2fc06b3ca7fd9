"""Ray casting against a triangle mesh: the one module that uses Open3D's ``RaycastingScene``.

Open3D intersects in float32 (a few 1e-5 mm at 400 mm); every hit is refined here in float64
against its triangle's plane, so distances and barycentric coordinates are exact to about 1e-12
relative. Misses are ``t = inf``, ``face_id = -1``, ``bary = nan``.
"""
from __future__ import annotations

import numpy as np

from .errors import InputError


def _o3d():
    import open3d as o3d  # heavy: imported only when rays are cast
    return o3d


class RayScene:
    """A mesh prepared once for many ray casts.

    Parameters
    ----------
    V : (n, 3) float
        Vertices.
    F : (m, 3) int
        Triangles (indices into ``V``).
    """

    def __init__(self, V: np.ndarray, F: np.ndarray):
        V = np.asarray(V, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64)
        if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
            raise InputError(f"ray casting needs V (n, 3) and F (m, 3) with m > 0, got {V.shape} and {F.shape}")
        if F.min() < 0 or F.max() >= len(V):
            raise InputError("face indices out of range of the vertex array")
        self.V = V
        self.F = F
        o3d = _o3d()
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)), o3d.core.Tensor(F.astype(np.uint32)))
        # Per-face data for the float64 refinement.
        self._A = V[F[:, 0]]
        self._E1 = V[F[:, 1]] - self._A
        self._E2 = V[F[:, 2]] - self._A
        n = np.cross(self._E1, self._E2)
        self._normals = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    @property
    def face_normals(self) -> np.ndarray:
        """Unit normals of the faces (right-hand rule on ``F``), ``(m, 3)``."""
        return self._normals

    def _rays(self, origins, directions):
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        if o.shape[0] == 1 and d.shape[0] > 1:
            o = np.broadcast_to(o, d.shape)
        if o.shape != d.shape:
            raise InputError(f"ray origins {o.shape} and directions {d.shape} must match")
        return o, d

    def cast(self, origins: np.ndarray, directions: np.ndarray):
        """First hit of each ray.

        Parameters
        ----------
        origins : (n, 3) float or (1, 3) float (shared origin)
        directions : (n, 3) float
            Need not be unit; ``t`` is measured in units of their length.

        Returns
        -------
        t : (n,) float64
            Ray parameter of the hit (``origin + t * direction``), ``inf`` on a miss.
        face_id : (n,) int64
            Index of the hit face, ``-1`` on a miss.
        bary : (n, 2) float64
            Barycentric coordinates ``(b1, b2)`` of the hit: ``P = (1-b1-b2) A + b1 B + b2 C``.
        """
        o, d = self._rays(origins, directions)
        o3d = _o3d()
        rays = np.concatenate([o, d], axis=1).astype(np.float32)
        ans = self._scene.cast_rays(o3d.core.Tensor(rays))
        prim = ans["primitive_ids"].numpy().astype(np.int64)
        hit = np.isfinite(ans["t_hit"].numpy())
        face_id = np.where(hit, prim, -1)
        t = np.full(len(o), np.inf)
        bary = np.full((len(o), 2), np.nan)
        idx = np.nonzero(hit)[0]
        if idx.size:
            f = face_id[idx]
            oo, dd = o[idx], d[idx]
            A, E1, E2 = self._A[f], self._E1[f], self._E2[f]
            # Moeller-Trumbore in float64 for the face Open3D found.
            p = np.cross(dd, E2)
            det = np.einsum("ij,ij->i", E1, p)
            s = oo - A
            b1 = np.einsum("ij,ij->i", s, p) / det
            q = np.cross(s, E1)
            b2 = np.einsum("ij,ij->i", dd, q) / det
            t[idx] = np.einsum("ij,ij->i", E2, q) / det
            bary[idx, 0] = b1
            bary[idx, 1] = b2
        return t, face_id, bary

    def nearest_faces(self, points: np.ndarray) -> np.ndarray:
        """The face nearest to each point, as Open3D finds it (in float32: where two faces are
        within about 1e-7 of the mesh size as near, either may come back).

        Parameters
        ----------
        points : (n, 3) float

        Returns
        -------
        face_id : (n,) int64
        """
        P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(P) == 0:
            return np.zeros(0, np.int64)
        o3d = _o3d()
        ans = self._scene.compute_closest_points(o3d.core.Tensor(P.astype(np.float32)))
        return ans["primitive_ids"].numpy().astype(np.int64)

    def occluded(self, origins: np.ndarray, directions: np.ndarray, t_max) -> np.ndarray:
        """Whether anything lies on each ray between ``t = 0`` and ``t_max`` (shadow rays).

        Parameters
        ----------
        origins, directions : (n, 3) float
        t_max : float or (n,) float

        Returns
        -------
        blocked : (n,) bool
        """
        o, d = self._rays(origins, directions)
        o3d = _o3d()
        rays = np.concatenate([o, d], axis=1).astype(np.float32)
        tmax = np.broadcast_to(np.asarray(t_max, dtype=np.float32), (len(o),))
        ans = self._scene.cast_rays(o3d.core.Tensor(rays))
        t = ans["t_hit"].numpy()
        return np.isfinite(t) & (t < tmax)


def cast_rays(V: np.ndarray, F: np.ndarray, origins: np.ndarray, directions: np.ndarray):
    """First hit of each ray on the mesh ``(V, F)``; see :meth:`RayScene.cast`.

    Returns
    -------
    t : (n,) float, face_id : (n,) int, bary : (n, 2) float
    """
    return RayScene(V, F).cast(origins, directions)
