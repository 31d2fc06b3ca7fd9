"""The strips: from a conformal map to two woven families of flattened strips, and their files.

Data moves one way through the modules (each imports only those above it)::

    frame          the strip frame: both families' cut lines are levels of (s, t)
    quasiconformal the option that evens the widths along the leaves, the crossing angle bounded
    levels         where the cut lines go: even mean widths, narrowed where the surface bends
    fallbacks      the even placement when a measured one cannot be used (said in the report)
    crossings      the crossings of the cut lines on the mesh, the cells between them
    measured_levels  cut lines placed by the measured sag of the rungs (where the estimate fails)
    quads          the quads of a strip and the two triangles each folds into
    flatten        unfolding a chain of quads into the plane
    flatten_report what is cut against the quads, the folds, the crossings the paper must stretch over
    marks          crossing marks where the surface normal pierces both strips (marks that meet)
    widths         a minimum width: strips that end in pairs where they crowd; the width figures
    weave          over and under (a plain weave) and the crossing marks
    assembly       chains of quads made into strips: unfolded, split, woven, marked, measured
    tracing        higher genus: leaves traced across the cut on rounded periods
    forks, boundary_fill   higher genus: caps around the zeros, boundary cells along the boundary
    genus          higher genus: the strips of a map with more than two periods
    build          :func:`build_strips`, the entry point (dispatches to genus)
    bounds         how many strips any placement of cut lines needs (rung sag bound)
    export, render ``strips.json``, ``strips.svg``, the assembly guide; the picture of the weave

The distance to the mesh is :mod:`geometry.mesh_distance`.
"""
from .assembly import Strip, StripSet
from .bounds import rung_sag_bound
from .build import build_strips, strip_counts
from .export import assembly_guide, strips_json, strips_svg
from .render import render_weave

__all__ = ["Strip", "StripSet", "build_strips", "strip_counts", "rung_sag_bound", "strips_json", "strips_svg",
           "assembly_guide", "render_weave"]
