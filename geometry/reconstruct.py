"""Surface from the merged cloud: screened Poisson, trimmed where no view looked, one component.

Screened Poisson always returns a closed surface; where the views saw nothing (the underside of an
object on a turntable) it invents one. Its per-vertex density says where samples supported the
surface. Densities are log-like (the octree depth the samples reached), so the trim threshold is
the median minus an offset, not a blind quantile that would cut valid surface on a well-covered
object (shared notes). A second trim drops what lies farther from any sample than a few voxels:
the smooth skirt Poisson extrapolates past the edge of the seen region. Leftover outliers come
out as tiny closed "bubbles"; keeping the largest component removes them.

Where a closed surface is wanted anyway, Poisson's surface over the unseen region is a guess that
can bulge millimetres off (the simulated ring's underside: up to 4 to 10 mm); :func:`fair_unseen`
replaces it there by the smoothest surface that continues the seen one (a biharmonic fill).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from . import open3d_cloud as o3c
from .errors import InputError
from .laplacian import face_geometry, laplacian
from .sparse_solve import factorize
from .topology import connected_components, edge_topology, remove_unreferenced

__all__ = ["poisson_depth", "poisson_surface", "trim_surface", "reconstruct_surface", "fair_unseen"]


def poisson_depth(points, cell, *, scale=1.1, lowest=5, highest=10):
    """The octree depth whose finest cells are closest (within a factor sqrt 2) to ``cell`` mm."""
    extent = float(np.ptp(np.asarray(points), axis=0).max()) * scale
    depth = int(np.round(np.log2(max(extent / cell, 2.0))))
    return int(np.clip(depth, lowest, highest))


def poisson_surface(points, normals, *, depth, threads=1):
    """Screened Poisson's closed surface and its per-vertex density.

    ``threads`` as in :func:`geometry.open3d_cloud.poisson`: the default, one, is reproducible.

    Returns
    -------
    V : (v, 3) float64
    F : (f, 3) int64
    density : (v,) float64

    Raises
    ------
    InputError
        If there are too few points, or Poisson returns nothing.
    """
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if len(points) < 100:
        raise InputError(f"only {len(points)} points to reconstruct a surface from",
                         hint="the scan is nearly empty: check the views")
    V, F, density = o3c.poisson(points, normals, depth=depth, threads=threads)
    if len(F) == 0:
        raise InputError("surface reconstruction failed: screened Poisson returned no surface",
                         hint="the cloud may be too sparse or its normals inconsistent; re-scan, "
                              "or try --closed")
    return V, F, density


def trim_surface(V, F, density, points, *, trim=True, density_offset=1.5, max_distance=None, gap_rings=4):
    """Cut what no sample supports and keep the largest piece.

    Parameters
    ----------
    V, F, density : Poisson's output.
    points : (n, 3) float
        The samples it was reconstructed from.
    trim : bool
        False keeps the whole closed surface (only small stray pieces go).
    density_offset : float
        Vertices with density below ``median - density_offset`` are cut. Measured on simulated
        turntable scans: ``median - 1`` also cut 7% of the surface the views saw (sparse, grazing
        regions have low density), ``median - 1.5`` under 1%.
    max_distance : float, optional
        Vertices farther than this (mm) from every sample are cut too (only with ``trim``).
    gap_rings : int
        The kept region is closed morphologically (grown, then shrunk, by this many rings of
        vertices): narrow unseen bands (a crease no camera looked into) stay bridged instead of
        cutting the seen surface into pieces, and notches in the border are filled, while large
        unseen regions stay open.

    Returns
    -------
    V : (k, 3) float64
    F : (m, 3) int64
    report : dict
        ``trimmed_vertices``, ``removed_components``, ``removed_component_faces``,
        ``removed_share`` (the share of the trimmed surface's faces in pieces other than the largest).

    Raises
    ------
    InputError
        If nothing is left.
    """
    drop = np.zeros(len(V), dtype=bool)
    report = {}
    if trim:
        threshold = float(np.median(density) - density_offset)
        drop |= density < threshold
        report["density_threshold"] = threshold
        if max_distance is not None:
            drop |= o3c.nearest_distances(V, np.asarray(points, dtype=np.float64)) > max_distance
        if gap_rings and drop.any():
            drop = ~_close_mask(~drop, F, gap_rings)
    report["trimmed_vertices"] = int(drop.sum())
    F = F[~drop[F].any(1)]
    if len(F) == 0:
        raise InputError("surface reconstruction failed: nothing is left after trimming the "
                         "unsupported surface", hint="the views are too sparse; re-scan with more points")
    count, labels = connected_components(F)
    keep = labels == 0
    report["removed_components"] = int(count - 1)
    report["removed_component_faces"] = int((~keep).sum())
    report["removed_share"] = float((~keep).mean())
    V, F, _ = remove_unreferenced(V, F[keep])
    return V, F, report


def _close_mask(keep, F, rings):
    """Morphological closing of a vertex mask on the mesh graph: dilate ``rings`` times, then erode."""
    n = len(keep)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(2 * len(E)), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])),
                      shape=(n, n)).tocsr()
    grown = keep.copy()
    for _ in range(rings):
        grown |= (A @ grown.astype(np.float64)) > 0
    for _ in range(rings):
        grown &= ~((A @ (~grown).astype(np.float64)) > 0)
    return grown | keep


def reconstruct_surface(points, normals, *, depth, trim=True, density_offset=1.5, max_distance=None,
                        threads=1):
    """Screened Poisson reconstruction with density trimming and small-component removal.

    Parameters
    ----------
    points : (n, 3) float
        The merged, registered cloud (mm).
    normals : (n, 3) float
        Outward unit normals.
    depth : int
        Poisson octree depth (see :func:`poisson_depth`).
    trim, density_offset, max_distance :
        See :func:`trim_surface`.
    threads : int
        Poisson's threads; the default, one, gives the same surface on every run
        (:func:`geometry.open3d_cloud.poisson`).

    Returns
    -------
    V : (v, 3) float64
    F : (f, 3) int64
    report : dict
        ``depth``, ``poisson_vertices``, ``poisson_faces`` and :func:`trim_surface`'s figures.
    """
    V, F, density = poisson_surface(points, normals, depth=depth, threads=threads)
    report = {"depth": int(depth), "poisson_vertices": int(len(V)), "poisson_faces": int(len(F))}
    V, F, trimmed = trim_surface(V, F, density, points, trim=trim, density_offset=density_offset,
                                 max_distance=max_distance)
    return V, F, {**report, **trimmed}


def fair_unseen(V, F, points, *, max_distance):
    """Move the vertices no sample supports onto the smoothest surface continuing the rest.

    The vertices farther than ``max_distance`` from every sample are solved for as the minimum of
    the discrete Willmore-like energy ``x^T L M^-1 L x`` (biharmonic: ``L`` the cotangent
    Laplacian, ``M`` the lumped vertex areas, both of the given surface) with every other vertex
    fixed, so the fill meets the seen surface in position and tangent and bends no more than it
    must. The connectivity (and so the topology) stays as it is.

    Parameters
    ----------
    V : (n, 3) float
        Vertices of a closed, edge-manifold surface (mm).
    F : (m, 3) int
    points : (k, 3) float
        The samples the surface was reconstructed from.
    max_distance : float
        Vertices farther than this (mm) from every sample are moved.

    Returns
    -------
    V : (n, 3) float64
        A copy, the unsupported vertices moved.
    report : dict
        ``faired_vertices`` (how many moved), ``faired_share`` (their share), ``max_move_mm``.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    free = o3c.nearest_distances(V, np.asarray(points, dtype=np.float64)) > max_distance
    report = {"faired_vertices": int(free.sum()), "faired_share": float(free.mean()), "max_move_mm": 0.0}
    if not free.any() or free.all():
        return V.copy(), report
    E, FE = edge_topology(F)[:2]
    L = laplacian(V, F, E, FE)
    area, _ = face_geometry(V, F)
    mass = np.bincount(F.reshape(-1), weights=np.repeat(area / 3.0, 3), minlength=len(V))
    Q = (L @ sp.diags(1.0 / np.maximum(mass, 1e-12)) @ L).tocsr()
    f, c = np.flatnonzero(free), np.flatnonzero(~free)
    X = V.copy()
    try:
        X[f] = factorize(Q[f][:, f]).solve(-(Q[f][:, c] @ V[c]))
    except Exception as exc:  # noqa: BLE001 - CHOLMOD's not-positive-definite error has no common base
        # obtuse triangles can make the energy indefinite: then Poisson's own guess stays
        return V.copy(), dict(report, faired_vertices=0, faired_share=0.0, failed=str(exc))
    if not np.isfinite(X).all():
        return V.copy(), dict(report, faired_vertices=0, faired_share=0.0, failed="not finite")
    report["max_move_mm"] = float(np.linalg.norm(X[f] - V[f], axis=1).max())
    return X, report
