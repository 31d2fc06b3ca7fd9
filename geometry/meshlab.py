"""The one module that imports pymeshlab: repair, isotropic remeshing, hole closing, checks.

pymeshlab renamed its filters in 2022.2 and is pinned at 2025.7; every call goes through here.
The recipe follows what was measured on scans (shared notes): raw Poisson output is unfit for
cotangent maps, so remove small pieces, repair non-manifold edges by removing faces ('Split
Vertices' blew a torus up fivefold), decimate toward the target, close small holes (cheap once
the mesh is small; the hole filler is slow on a million faces even when there is nothing to
close), remesh isotropically with the crease angle at 180 degrees (the default 30 freezes scan
noise as creases), repair again, straighten open borders, and flip edges toward Delaunay.

Meshes are ``V : (n, 3) float64`` and ``F : (m, 3) int64`` in and out.
"""
from __future__ import annotations

import numpy as np
import pymeshlab

from .errors import InputError
from .topology import boundary_loops, connected_components, loop_length, remove_unreferenced

__all__ = ["edge_for_vertices", "fill_holes", "remesh", "topological_measures", "self_intersections", "surface_area"]


def _meshset(V, F):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.ascontiguousarray(V, np.float64),
                               face_matrix=np.ascontiguousarray(F, np.int32)))
    return ms


def _arrays(ms):
    m = ms.current_mesh()
    return (np.asarray(m.vertex_matrix(), dtype=np.float64).copy(),
            np.asarray(m.face_matrix(), dtype=np.int64).copy())


def surface_area(V, F):
    """Total triangle area (mm^2)."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    return float(0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum())


def edge_for_vertices(area, vertices):
    """The edge length of an equilateral mesh of ``vertices`` vertices covering ``area``.

    A closed mesh has about twice as many faces as vertices, each of area sqrt(3)/4 L^2, so
    L = sqrt(2 A / (sqrt(3) V)).
    """
    return float(np.sqrt(2.0 * area / (np.sqrt(3.0) * max(int(vertices), 4))))


def topological_measures(V, F):
    """pymeshlab's topological measures (non-manifold edges and vertices, holes, genus, ...)."""
    ms = _meshset(V, F)
    return {k: (int(v) if isinstance(v, (int, np.integer)) and not isinstance(v, bool) else v)
            for k, v in ms.get_topological_measures().items()}


def self_intersections(V, F):
    """Number of faces that intersect another face of the mesh (pymeshlab's selection filter)."""
    ms = _meshset(V, F)
    ms.compute_selection_by_self_intersections_per_face()
    return int(ms.current_mesh().selected_face_number())


def _clean(ms):
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_null_faces()
    ms.meshing_repair_non_manifold_edges(method="Remove Faces")
    ms.meshing_repair_non_manifold_vertices(vertdispratio=0.0)
    ms.meshing_remove_unreferenced_vertices()


def _keep_largest(ms):
    V, F = _arrays(ms)
    count, labels = connected_components(F)
    if count > 1:
        V, F, _ = remove_unreferenced(V, F[labels == 0])
        ms.clear()
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=F.astype(np.int32)))
    return count - 1


def _isotropic(ms, edge, iterations, max_surface_distance, selected=False):
    ms.meshing_isotropic_explicit_remeshing(
        iterations=int(iterations), adaptive=False, selectedonly=selected,
        targetlen=pymeshlab.PureValue(float(edge)), featuredeg=180.0, checksurfdist=True,
        maxsurfdist=pymeshlab.PureValue(float(max_surface_distance)), splitflag=True,
        collapseflag=True, swapflag=True, smoothflag=True, reprojectflag=True)


def remesh(V, F, *, edge=None, target_vertices=None, iterations=8, max_hole_edges=None,
           max_surface_distance=None, decimate=True):
    """Repair and isotropically remesh a reconstructed surface.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    edge : float, optional
        Target edge length (mm).
    target_vertices : int, optional
        Target vertex count instead: the edge is derived from the area, and corrected once after a
        first pass. Exactly one of ``edge`` and ``target_vertices`` is given.
    iterations : int
        Isotropic remeshing iterations.
    max_hole_edges : int, optional
        Holes bounded by at most this many edges are closed before remeshing (so the patches
        are remeshed too); larger boundaries stay open. None or 0 closes nothing.
    max_surface_distance : float, optional
        How far (mm) a remeshing step may move the surface; default a quarter of the edge.
    decimate : bool
        Decimate (quadric edge collapse, topology kept) to 1.3 times the target face count first.

    Returns
    -------
    V : (k, 3) float64
    F : (f, 3) int64
    report : dict
        ``edge_mm`` (the edge used), ``closed_holes``, ``removed_components``,
        ``smoothed_border``.

    Raises
    ------
    InputError
        If pymeshlab gives up on the surface.
    """
    try:
        return _remesh(V, F, edge=edge, target_vertices=target_vertices, iterations=iterations,
                       max_hole_edges=max_hole_edges, max_surface_distance=max_surface_distance,
                       decimate=decimate)
    except pymeshlab.PyMeshLabException as exc:
        raise InputError(f"surface reconstruction failed: remeshing stopped ({exc})",
                         hint="the reconstructed surface is degenerate; re-scan, or try a larger edge") from None


def _remesh(V, F, *, edge, target_vertices, iterations, max_hole_edges, max_surface_distance, decimate):
    if (edge is None) == (target_vertices is None):
        raise ValueError("give exactly one of edge and target_vertices")
    ms = _meshset(V, F)
    _clean(ms)
    report = {"removed_components": _keep_largest(ms)}
    area = float(ms.get_geometric_measures()["surface_area"])
    if edge is None:
        edge = edge_for_vertices(area, target_vertices)
    edge = float(edge)
    target_faces = int(area / (np.sqrt(3.0) / 4.0 * edge ** 2))
    # Decimating close to the target first is cheaper than letting the remesher collapse a fine
    # mesh: on a 245k-face Poisson surface to 50k vertices, 1.3x and 8 iterations took 12 s of CPU
    # against 16 s for 2x and 12 iterations, at the same triangle quality.
    if decimate and ms.current_mesh().face_number() > 1.5 * target_faces:
        ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(1.3 * target_faces), qualitythr=0.5,
                                                    preserveboundary=True, boundaryweight=2.0,
                                                    preservenormal=True, preservetopology=True,
                                                    optimalplacement=True, planarquadric=True,
                                                    autoclean=True)
    surface = edge / 4.0 if max_surface_distance is None else float(max_surface_distance)
    # small holes are closed before remeshing, so that the remesher evens out the filler's fans
    report["closed_holes"] = _close_small_holes(ms, max_hole_edges)
    _isotropic(ms, edge, iterations, surface)
    if target_vertices is not None:
        got = ms.current_mesh().vertex_number()
        corrected = edge * np.sqrt(got / target_vertices)
        if abs(got / target_vertices - 1) > 0.05:  # correct once, as the shared notes advise
            edge = float(corrected)
            _isotropic(ms, edge, max(iterations // 2, 4), surface)
    report["edge_mm"] = edge
    _clean(ms)
    report["removed_components"] += _keep_largest(ms)
    report["smoothed_border"] = _smooth_border(ms, edge, surface, iterations)
    # a border straightened next to a fold can cross itself: cut crossing faces out
    report["removed_self_intersecting_faces"] = _remove_self_intersections(ms)
    # repairs can leave a pinhole or two (a removed non-manifold fan): fill those, nothing larger
    report["closed_holes"] += _close_small_holes(ms, min(max_hole_edges or 0, 12))
    _clean(ms)
    report["removed_components"] += _keep_largest(ms)
    # Delaunay flips leave the surface where it is and remove most negative cotangent weights
    ms.meshing_edge_flip_by_planar_optimization(planartype="delaunay", iterations=0)
    ms.meshing_remove_unreferenced_vertices()
    V, F = _arrays(ms)
    return V, F, report


def _smooth_border(ms, edge, surface, iterations):
    """Straighten a ragged open border, then remesh next to it.

    Where density trimming cut the surface its border zigzags through Poisson's fine triangles;
    the remesher keeps border vertices on that zigzag and leaves slivers along it. Smoothing the
    border polyline by itself (MeshLab's Laplacian with ``boundary``: border vertices move only
    along the border) and remeshing a band along it removes them.
    """
    if ms.get_topological_measures()["boundary_edges"] == 0:
        return False
    ms.set_selection_none()
    ms.compute_selection_from_mesh_border()
    ms.apply_coord_laplacian_smoothing(stepsmoothnum=3, boundary=True, cotangentweight=False, selected=True)
    for _ in range(3):
        ms.apply_selection_dilatation()
    _isotropic(ms, edge, max(iterations // 2, 4), surface, selected=True)
    ms.set_selection_none()
    _clean(ms)
    return True


def _remove_self_intersections(ms):
    ms.set_selection_none()
    ms.compute_selection_by_self_intersections_per_face()
    count = int(ms.current_mesh().selected_face_number())
    if count:
        ms.meshing_remove_selected_faces()
        ms.meshing_remove_unreferenced_vertices()
        _clean(ms)
    ms.set_selection_none()
    return count


def _close_small_holes(ms, max_hole_edges):
    """Close holes bounded by at most ``max_hole_edges`` edges; return how many were closed."""
    if not max_hole_edges or ms.get_topological_measures()["boundary_edges"] == 0:
        return 0
    V, F = _arrays(ms)
    small = [loop for loop in boundary_loops(F) if len(loop) <= max_hole_edges]
    if not small:
        return 0
    ms.set_selection_none()
    ms.meshing_close_holes(maxholesize=int(max_hole_edges) + 1, selected=False, newfaceselected=False,
                           selfintersection=True, refinehole=False)
    return len(small)


def fill_holes(V, F, keep: int = 1):
    """Close every boundary loop of a surface but its ``keep`` longest.

    A scan's small holes (where the scanner saw nothing) make a sphere with several boundaries,
    whose strips cannot be evened the way a disc's or an annulus's are; closed, the strips run
    over them. The patches are pymeshlab's hole filling on the loops' own vertices (no
    self-intersections) where every loop to close has fewer edges than the loops kept (its
    filter closes by edge count), else a fan round a new vertex at each loop's centre. The
    given vertices and faces keep their indices.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    keep : int
        How many of the longest loops (by length) stay open.

    Returns
    -------
    V : (n + a, 3) float64
    F : (m + k, 3) int64
        Copies, new vertices and the patches' faces after the given ones.
    report : dict
        ``filled`` (loops closed), ``filled_mm`` (their lengths), ``kept_mm`` (the open loops'),
        ``how`` (``"pymeshlab"`` or ``"fans"``).
    """
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    loops = sorted(boundary_loops(F), key=lambda x: loop_length(V, x), reverse=True)
    kept, small = loops[:keep], loops[keep:]
    report = {"filled": 0, "filled_mm": [round(loop_length(V, x), 3) for x in small],
              "kept_mm": [round(loop_length(V, x), 3) for x in kept], "how": None}
    if not small:
        return V.copy(), F.copy(), report
    if not kept or max(len(x) for x in small) < min(len(x) for x in kept):
        limit = min(len(x) for x in kept) if kept else max(len(x) for x in small) + 1
        ms = _meshset(V, F)
        try:
            ms.meshing_close_holes(maxholesize=int(limit), selected=False, newfaceselected=False,
                                   selfintersection=True, refinehole=False)
            V2, F2 = _arrays(ms)
        except pymeshlab.PyMeshLabException:
            V2, F2 = V, F
        if len(V2) == len(V) and np.array_equal(F2[:len(F)], F) and len(boundary_loops(F2)) == len(kept):
            report.update(filled=len(small), how="pymeshlab")
            return V2, F2, report
    # A fan round each loop's centre: the loop runs with the faces beside it, so the patch's
    # faces take the loop backwards to face the same way.
    newV, newF = [V], [F]
    n = len(V)
    for loop in small:
        c = n + sum(len(x) for x in newV[1:])
        newV.append(V[loop].mean(axis=0, keepdims=True))
        newF.append(np.stack([np.roll(loop, -1), loop, np.full(len(loop), c)], axis=1))
    report.update(filled=len(small), how="fans")
    return np.concatenate(newV), np.concatenate(newF).astype(np.int64), report
