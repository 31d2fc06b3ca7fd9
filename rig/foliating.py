"""The foliate stage: mesh file in, conformal map and its report out (and strips when asked).

Writes into ``out_dir``:

- ``report.json``: topology, case, corners, modulus / tau, zeros, residuals, quality, timings;
- ``conformal.obj``: the mesh cut open along the cut graph, ``vt`` the conformal coordinates of
  each face corner (``f v/vt``), scaled so the image's shorter period or side is 1;
- ``conformal.png``: a shaded view coloured by a checkerboard of the conformal coordinates;
- with ``strips``/``strips_v``/``width``/``size``: what :mod:`rig.strips_stage` writes.

Vertex indices in the report (``corners``, ``punctures``, ``zero_vertices``) are those of the
input file; ``zero_vertices_obj`` are those of ``conformal.obj`` (which may add vertices where a
chord between two boundary vertices was split).
"""
from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from geometry.conformal import conformal_map
from geometry.errors import InputError
from geometry.files import atomic_write_json
from geometry.mesh_io import read_mesh, write_obj
from geometry.quality import conformality
from geometry.strips.widths import SPREAD_TARGET
from geometry.topology import (boundary_loops, check_mesh, connected_components, edge_topology,
                               keep_largest_component, loop_length, mesh_topology, _used_vertices)

log = logging.getLogger(__name__)

__all__ = ["foliate", "write_conformal_obj"]


def _quiet(fraction, message=""):
    return None


def _filled(V, F):
    """The surface with the holes closed whose strips would not regroup (see :func:`foliate`):
    ``(V, F, report or None)``."""
    et = edge_topology(F)  # for the topology and the loops both
    topo = mesh_topology(V, F, edge_topo=et)
    g, b = topo["genus"], topo["boundaries"]
    if b == 0 or (g == 0 and b <= 2):  # a sphere, a disc or an annulus: its strips regroup
        return V, F, None
    keep = 0  # a surface of genus 1 or more: closed (a torus maps as one, its strips regroup)
    if g == 0:
        # A sphere with holes: its boundaries that are much longer than the rest stay (a face
        # scan's edge, with an eye hole), up to two; holes alike are all closed (a bust's).
        L = sorted((loop_length(V, x) for x in boundary_loops(F, edge_topo=et)), reverse=True)
        keep = 1 if L[0] >= 2 * L[1] else (2 if L[1] >= 2 * L[2] else 0)
    from geometry.meshlab import fill_holes  # pymeshlab, only when there are holes to close

    V2, F2, rep = fill_holes(V, F, keep=keep)
    kind = {0: "a closed surface", 1: "a disc", 2: "an annulus"}[keep]
    rep = {**rep, "new_vertices": int(len(V2) - len(V)), "boundaries_before": int(b), "genus": int(g),
           "note": (("the surface's hole was closed" if b == 1 else f"the surface's {b} holes were closed")
                    if rep["filled"] == b else f"{rep['filled']} of the surface's {b} holes were closed")
                   + f", so that it maps as {kind} and its strips regroup and even out (with its holes it "
                   "maps by traced leaves, whose strips do not yet); the strips run over the patches. "
                   "--keep-holes keeps them"}
    return V2, F2, rep


def write_conformal_obj(path, cmap):
    """Write the cut-open mesh with per-corner ``vt`` (corners with equal vertex and uv share one).

    Returns
    -------
    vt_count : int
    """
    F = cmap.F
    uv = cmap.uv.reshape(-1)
    vid = F.reshape(-1)
    # Corners of one vertex inside the disk agree up to rounding; across a seam they differ.
    tol = 1e-9 * max(1.0, float(np.abs(uv).max()))
    ku, kv = np.round(uv.real / tol), np.round(uv.imag / tol)
    order = np.lexsort((kv, ku, vid))
    new = np.ones(len(order), bool)
    new[1:] = (np.diff(vid[order]) != 0) | (np.diff(ku[order]) != 0) | (np.diff(kv[order]) != 0)
    inverse = np.empty(len(order), np.int64)
    inverse[order] = np.cumsum(new) - 1
    first = order[new]  # one corner per distinct (vertex, uv)
    vt = np.stack([uv.real[first], uv.imag[first]], 1)
    write_obj(path, cmap.V, F, uv=vt, uv_faces=inverse.reshape(-1, 3))
    return len(vt)


def _check_input(V, F, mesh_path):
    """Refuse a malformed mesh before any stage of the map meets it (an InputError naming the file,
    what is wrong and what to do): :func:`geometry.topology.check_mesh` (degenerate triangles,
    non-manifold edges and vertices, orientability; several components are handled later), and
    duplicate vertices, two vertices of the faces at one position (an unwelded seam: the surface
    is torn there and its topology is not the object's)."""
    check_mesh(V, F, path=mesh_path, allow_components=True)
    used = _used_vertices(np.asarray(F, dtype=np.int64))
    P = np.asarray(V, dtype=np.float64)[used]
    order = np.lexsort(P.T[::-1])
    same = np.flatnonzero((P[order[1:]] == P[order[:-1]]).all(axis=1))
    if len(same):
        a, b = used[order[same[0]]], used[order[same[0] + 1]]
        raise InputError(f"{len(same)} duplicate vertices (two vertices of the faces at one position), e.g. "
                         f"vertices {a} and {b} at {np.round(P[order[same[0]]], 3).tolist()}: the surface is "
                         "torn there", path=mesh_path,
                         hint="weld them (pymeshlab meshing_merge_close_vertices, or Open3D "
                              "merge_close_vertices) and save the mesh again")


def foliate(mesh_path, out_dir, *, corners=None, strips=None, strips_v=None, width=None, size=None, min_width=None,
            quasi_conformal=None, even_widths=SPREAD_TARGET,
            keep_largest=False, punctures=None, form="auto", keep_holes=False, progress=None) -> dict:
    """Conformal map of a mesh file, with its report, OBJ and preview (and strips when asked).

    Parameters
    ----------
    mesh_path : str or os.PathLike
        PLY, OBJ, OFF or STL.
    out_dir : str or os.PathLike
        Output folder (created).
    corners : sequence of 4 int, optional
        Disk case: boundary corners in boundary order (input vertex indices).
    strips, strips_v : int, optional
        Number of strips in the two directions (handed to :mod:`rig.strips_stage`).
    width, size : float, optional
        Strip width and object size in millimetres (handed to :mod:`rig.strips_stage`).
    min_width : float, optional
        The narrowest strip in millimetres, tips apart (None or 0: no minimum).
    quasi_conformal : float, optional
        Degrees of crossing angle the strips may give up for even widths (0: conformal; None: 15
        with ``min_width`` and ``even_widths``, conformal otherwise).
    even_widths : float, optional
        With ``min_width``: regroup the strips so a family's widths stay within this many times each
        other (95th to 5th percentile), with twice the cut lines where the asked count cannot
        (None or 0: off; see :func:`rig.strips_stage.write_strips`).
    keep_largest : bool
        Keep only the largest component instead of refusing a mesh of several.
    keep_holes : bool
        With strips asked for: keep a surface's holes as they are. By default a sphere with
        three or more boundaries keeps those much longer than the rest (twice the next, up to
        two: a face scan's edge beside an eye hole) and a surface of genus 1 or more none: the
        others are closed
        (:func:`geometry.meshlab.fill_holes`), since the strips of a disc, an annulus or a closed
        surface regroup and even out and those of the rest do not; ``report["holes_filled"]``
        says so.
    punctures : sequence of 2 int, optional
        Sphere case: the vertices to puncture (input vertex indices).
    form : {"auto", "even", "uniform"}
        Genus 2 and above: which holomorphic form (see :func:`geometry.conformal.conformal_map`):
        the one with the most even strip widths, the most uniform ``|omega|``, or ``"auto"``
        (even on genus 2, uniform above).
    progress : callable, optional
        ``progress(fraction, message)``.

    Returns
    -------
    report : dict
        What ``report.json`` holds.
    """
    progress = progress or _quiet
    t_start = time.perf_counter()
    mesh_path = Path(mesh_path)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("the output path exists and is not a folder", path=out_dir,
                         hint="give --out a folder name")
    wants_strips = any(x is not None for x in (strips, strips_v, width, size))
    if wants_strips:
        from rig.strips_stage import strip_options

        # refuse bad strip options before minutes of work
        strip_options(strips, strips_v, width, size, min_width, even_widths)
    timings = {}
    progress(0.0, "reading the mesh")
    t = time.perf_counter()
    V, F = read_mesh(mesh_path)
    _check_input(V, F, mesh_path)
    timings["read"] = time.perf_counter() - t
    input_index = np.arange(len(V))
    dropped = None
    count, labels = connected_components(F)
    if count > 1 and keep_largest:
        sizes = np.bincount(labels)
        V, F, input_index = keep_largest_component(V, F)
        dropped = {"components": int(count - 1), "faces": int(sizes[1:].sum())}
        log.info("kept the largest of %d components", count)
    holes = None
    if wants_strips and not keep_holes and (count == 1 or keep_largest):
        V, F, holes = _filled(V, F)
        if holes:
            log.info("closed %d holes of the surface for its strips", holes["filled"])
            input_index = np.concatenate([input_index, np.full(holes["new_vertices"], -1, np.int64)])
    known = input_index >= 0  # the patches' centres are no vertices of the file
    to_local = np.full(int(input_index[known].max()) + 1 if known.any() else 0, -1, np.int64)
    to_local[input_index[known]] = np.flatnonzero(known)

    def local(idx, what):
        if idx is None:
            return None
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        if (idx < 0).any() or (idx >= len(to_local)).any() or (to_local[idx] < 0).any():
            raise InputError(f"{what} {idx.tolist()} are not vertices of the kept mesh", path=mesh_path,
                             hint="vertex indices are 0-based and must lie on the mesh"
                                  + (" (inside the largest component)" if dropped else ""))
        return to_local[idx]

    lc = local(corners, "corners")
    lp = local(punctures, "punctures")
    progress(0.1, "conformal map")
    try:
        cmap = conformal_map(V, F, corners=lc, punctures=lp, form=form)
    except InputError as exc:
        raise InputError(exc.message, path=exc.path or mesh_path, hint=exc.hint) from None
    info = cmap.info
    timings.update(info["timings_s"])
    # Indices of the conformal map's own mesh back to the input file.
    cm_to_input = input_index[info["input_vertex"]] if "input_vertex" in info else input_index
    n_in = len(cm_to_input)
    if cmap.case == "sphere":
        cm_to_input = cm_to_input[info["punctured_vertex"]]
        n_in = len(cm_to_input)

    def to_input(idx):
        idx = np.asarray(idx, dtype=np.int64)
        return np.where(idx < n_in, cm_to_input[np.minimum(idx, n_in - 1)], -1)

    out_dir.mkdir(parents=True, exist_ok=True)
    progress(0.6, "writing conformal.obj")
    t = time.perf_counter()
    vt_count = write_conformal_obj(out_dir / "conformal.obj", cmap)
    timings["write_obj"] = time.perf_counter() - t
    quality = conformality(cmap.V, cmap.F, cmap.uv)
    progress(0.7, "rendering conformal.png")
    t = time.perf_counter()
    files = {"obj": "conformal.obj", "png": "conformal.png"}
    try:
        from geometry.render import render_png

        render_png(out_dir / "conformal.png", cmap.V, cmap.F, uv=cmap.uv)
    except (ImportError, OSError) as exc:  # a preview is not worth failing the stage for
        log.warning("no preview: %s", exc)
        files["png"] = None
        files["png_error"] = str(exc)
    timings["render"] = time.perf_counter() - t

    topo = info["topology"]
    report = {
        "mesh": str(mesh_path),
        "topology": {k: topo[k] for k in ("vertices", "faces", "components", "boundaries", "euler", "genus")},
        "case": cmap.case,
        "scale": float(cmap.scale),
        "periods": [[float(p.real), float(p.imag)] for p in np.atleast_1d(cmap.periods)],
        "zeros": int(cmap.zero_multiplicities.sum()),
        "zero_vertices": to_input(cmap.zero_vertices).tolist(),
        "zero_vertices_obj": cmap.zero_vertices.tolist(),
        "zero_multiplicities": cmap.zero_multiplicities.tolist(),
        "zero_points": cmap.V[cmap.zero_vertices].tolist(),
        "residuals": info["residuals"],
        "quality": quality,
        "form": info.get("form"),
        "solver": info.get("solver"),
        "files": files,
        "conformal_obj": {"vertices": int(len(cmap.V)), "faces": int(len(cmap.F)), "vt": int(vt_count)},
    }
    if dropped:
        report["dropped"] = dropped  # the topology above is that of the kept component
    if holes:
        report["holes_filled"] = holes  # and of the surface with its holes closed
    if cmap.case == "quad":
        report["corners"] = to_input(cmap.corners).tolist()
        report["corners_auto"] = info["corners_auto"]
        report["modulus"] = info["modulus"]
        report["modulus_bounds"] = info["modulus_bounds"]
    if cmap.case in ("annulus", "sphere"):
        report["modulus"] = info["modulus"]
    if cmap.case == "sphere":
        report["punctures"] = (input_index[info["input_vertex"]] if "input_vertex" in info
                               else input_index)[info["punctures"]].tolist()
        report["punctures_auto"] = info["punctures_auto"]
    if cmap.case == "torus":
        report["tau"] = info["tau"]
    if cmap.case in ("higher_genus", "bordered"):
        report["expected_zeros"] = info.get("expected_zeros", info.get("double_cover", {}).get("expected_zeros"))
        report["uniformity"] = info.get("uniformity")
        if "form_choice" in info:
            report["form_choice"] = info["form_choice"]
    if cmap.case == "bordered":
        report["double_cover"] = info["double_cover"]
    if "cancelled_extrema" in info:
        report["cancelled_extrema"] = info["cancelled_extrema"]
    if wants_strips:
        progress(0.8, "strips")
        t = time.perf_counter()
        from rig.strips_stage import write_strips

        report["strips"] = write_strips(cmap, out_dir, strips=strips, strips_v=strips_v, width=width,
                                        size=size, progress=None, min_width=min_width,
                                        quasi_conformal=quasi_conformal, even_widths=even_widths)
        timings["strips"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t_start
    report["timings_s"] = {k: round(float(v), 4) for k, v in timings.items()}
    report["cpu_s"] = info.get("cpu_s", {})  # process CPU seconds of the conformal stages
    atomic_write_json(out_dir / "report.json", report)
    progress(1.0, "done")
    return report
