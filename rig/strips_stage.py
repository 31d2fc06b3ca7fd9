"""The strips stage of ``rig foliate``: from a conformal map to cut-ready strips in a job folder.

Writes ``strips.json``, ``strips.svg``, ``strips.png`` and ``assembly.md`` into ``out_dir`` (each
atomically) and returns the summary that ``report.json`` keeps under ``"strips"``.
"""
from __future__ import annotations

import dataclasses
import logging
import numbers
import time
from pathlib import Path

import numpy as np

from geometry.conformal_result import ConformalMap
from geometry.errors import InputError
from geometry.files import atomic_path, atomic_write_json, atomic_write_text
from geometry.strips import assembly_guide, build_strips, strips_json, strips_svg
from geometry.strips.contract import contract_faults, narrow_rungs, rung_widths, seam_ends, set_figures
from geometry.strips.widths import DEFAULT_MIN_WIDTH_MM, SPREAD_TARGET

__all__ = ["write_strips", "scaled_to_size", "strip_options", "narrow_strips", "checked_strips", "DEFAULT_STRIPS",
           "MIN_CUTTABLE_MM", "FALLBACK_COUNTS"]
log = logging.getLogger(__name__)

# Strips per family when only ``--size`` is given: the number the checks use (24 per
# family keeps the quads within 1% of the diagonal on a face scan; see geometry.strips.build).
DEFAULT_STRIPS = 24

# Below this a strip of paper or card tears when it is woven (and a laser's kerf takes a good part
# of it): the stage warns, naming the strips, rather than refuse, since a model may need them.
MIN_CUTTABLE_MM = 2.0


# The counts per family tried, in this order, when the strips asked for break the contract and no
# repair holds: the one that keeps it is named in the error (each is built and checked first).
FALLBACK_COUNTS = (12, 16, 8, 24)


def _contract_summary(ss, min_width):
    faults = contract_faults(ss.strips, min_width)
    return faults, {"strips": len(ss.strips), "broken": len(faults), **set_figures(ss.report),
                    "note": "every strip as written checked against geometry.strips.contract: a simple outline, "
                            "no overlap, every crossing on both partners, no rung under the minimum width beyond "
                            "the last 3 at each end, the sides within 0.1%; repairs: what was done to keep it"}


def checked_strips(cmap, strips, strips_v, *, width=None, equalize="sag", min_width=None, quasi_conformal=None,
                   even_widths=SPREAD_TARGET, progress=None):
    """:func:`geometry.strips.build_strips`, every strip then checked against the contract
    (:mod:`geometry.strips.contract`; the build has made its repairs, ``report["repairs"]``).

    Raises
    ------
    InputError
        Where a strip still breaks the contract: names the strips and what is wrong, and the strip
        count that keeps the contract on this surface (built and checked here), or, if none of
        :data:`FALLBACK_COUNTS` does, says so.
    """
    kw = dict(width=width, equalize=equalize, min_width=min_width or None, quasi_conformal=quasi_conformal,
              even_widths=even_widths or None)
    ss = build_strips(cmap, strips, strips_v, progress=progress, **kw)
    faults, summary = _contract_summary(ss, min_width)
    ss.report["contract"] = summary
    if not faults:
        return ss
    what = "; ".join(f"{sid}: {', '.join(w for _, w in f)}" for sid, f in list(faults.items())[:4])
    what += " ..." if len(faults) > 4 else ""
    tried = []
    for n in FALLBACK_COUNTS:
        if (n, n) == (ss.n_h, ss.n_v) or (width is None and (n, n) == (strips, strips_v)):
            continue
        alt = build_strips(cmap, n, n, **{**kw, "width": None})
        tried.append(n)
        if not contract_faults(alt.strips, min_width):
            raise InputError(f"{len(faults)} of {len(ss.strips)} strips break the strips' contract and no repair "
                             f"holds ({what})", hint=f"use --strips {n} --strips-v {n} (job parameters strips and "
                             f"strips_v: {n}), which keeps it on this surface (built and checked)")
    if min_width:
        alt = build_strips(cmap, strips, strips_v, **{**kw, "min_width": None})
        if not contract_faults(alt.strips, None):
            raise InputError(f"{len(faults)} of {len(ss.strips)} strips break the strips' contract and no repair "
                             f"holds ({what})", hint=f"no strip count tried keeps it at --min-width {min_width:g} "
                             f"({', '.join(map(str, tried))} per family); --min-width 0 (job parameter "
                             "min_width_mm: 0) does (built and checked)")
    raise InputError(f"{len(faults)} of {len(ss.strips)} strips break the strips' contract and no repair holds ({what})",
                     hint=f"no strip count tried keeps it ({', '.join(map(str, tried))} per family)"
                          + (", nor --min-width 0" if min_width else "") + ": this surface needs another mesh "
                          "(a finer --target-vertices, or the object scanned again)")


def narrow_strips(strip_set, min_width: float = MIN_CUTTABLE_MM) -> list[tuple[str, float]]:
    """The strips narrower than ``min_width`` mm somewhere beyond their tips, narrowest first.

    The tips are the contract's (:func:`geometry.strips.contract.narrow_rungs`): the last 3 rungs
    at each end, a closed loop's seam apart. A strip that ends at a boundary it meets at a slant,
    at a fork, at a junction or at a pinch cut tapers to a tip there, which cuts and weaves fine; a
    narrow waist, or a strip too narrow all along, does not.

    Returns ``[(strip id, narrowest flattened rung beyond the tips in mm), ...]``.
    """
    out = []
    for s in strip_set.strips:
        joins = getattr(s, "joins", None)
        seams = seam_ends(joins) if joins is not None else (bool(s.closed), bool(s.closed))
        narrow = narrow_rungs(s.quads2d, seams, min_width)
        if narrow.any():
            out.append((s.id, float(rung_widths(s.quads2d)[narrow].min())))
    return sorted(out, key=lambda item: item[1])


def _ratio_or_off(value) -> bool:
    """A ratio of wide to narrow strips (below 1 it asks for the impossible), or 0 for off.

    Not only numbers from the console: a job parameter may come from the web console's JSON.
    """
    return (isinstance(value, numbers.Real) and not isinstance(value, bool) and bool(np.isfinite(value))
            and (value == 0 or value >= 1))


def strip_options(strips=None, strips_v=None, width=None, size=None, min_width=None,
                  even_widths=SPREAD_TARGET) -> dict:
    """Check the strip options before any work and settle the counts.

    Call it before the conformal map (it needs no mesh): a bad value is refused at once instead of
    after minutes of work. ``--size`` alone (no ``--strips``, no ``--width``) asks for strips at a
    physical size: it gets :data:`DEFAULT_STRIPS` per family (with ``--strips-v`` as well, only the
    h strips get the default).

    Returns
    -------
    options : dict
        ``{"strips", "strips_v", "width", "size", "default_count"}`` for :func:`write_strips`.

    Raises
    ------
    InputError
        For a count below 1, a width or size that is not positive, a minimum width below 0, an
        even-widths ratio neither 0 (off) nor at least 1, or when neither a count, a width nor a
        size is given.
    """
    for name, value in (("--strips", strips), ("--strips-v", strips_v)):
        if value is not None and not (int(value) == value and int(value) >= 1):
            raise InputError(f"{name} must be a whole number of at least 1, got {value}",
                             hint=f"use {name} 24, for example")
    for name, value in (("--width", width), ("--size", size)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise InputError(f"{name} must be a positive number of millimetres, got {value}")
    if min_width is not None and not (np.isfinite(min_width) and min_width >= 0):
        raise InputError(f"--min-width must be a number of millimetres, 0 or more, got {min_width}",
                         hint=f"use --min-width {DEFAULT_MIN_WIDTH_MM:g} for paper, 0 for no minimum")
    if even_widths is not None and not _ratio_or_off(even_widths):
        raise InputError(f"--even-widths must be a ratio of at least 1 (or 0: off), got {even_widths}",
                         hint=f"use --even-widths {SPREAD_TARGET:g} to keep a family's widths within "
                              f"{SPREAD_TARGET:g} times each other, 0 to turn the evening off")
    default = strips is None and width is None
    if default and size is None:
        raise InputError("give the number of strips or a strip width", hint="use --strips N or --width MM")
    return {"strips": DEFAULT_STRIPS if default else strips,
            "strips_v": (DEFAULT_STRIPS if strips_v is None else strips_v) if default else strips_v,
            "width": width, "size": size, "default_count": default}


def scaled_to_size(cmap: ConformalMap, size):
    """The map with its mesh scaled so the longest bounding-box side is ``size`` mm.

    Returns
    -------
    cmap : ConformalMap
    factor : float
        1.0 when ``size`` is None (the mesh is taken to be in millimetres already).
    """
    if size is None:
        return cmap, 1.0
    if not size > 0:
        raise InputError(f"--size must be positive (millimetres), got {size}")
    V = np.asarray(cmap.V, float)
    side = float(np.ptp(V, axis=0).max())
    if side <= 0:
        raise InputError("the mesh has no extent; it cannot be scaled to a size")
    factor = float(size) / side
    return dataclasses.replace(cmap, V=V * factor), factor


def write_strips(cmap: ConformalMap, out_dir, *, strips=None, strips_v=None, width=None, size=None,
                 progress=None, equalize="sag", min_width=None, quasi_conformal=None,
                 even_widths=SPREAD_TARGET) -> dict:
    """Cut the surface into two woven strip families and write them to ``out_dir``.

    Parameters
    ----------
    cmap : ConformalMap
    out_dir : str or os.PathLike
    strips, strips_v : int, optional
        Number of h (v) strips; without ``strips_v`` the v strips get the h strips' mean width.
        With neither a count nor ``width`` but a ``size``: :data:`DEFAULT_STRIPS` per family
        (see :func:`strip_options`).
    width : float, optional
        Target strip width in mm, for the counts not given.
    size : float, optional
        Scale the model so its longest bounding-box side is this many mm first.
    progress : callable, optional
        ``progress(fraction, message)``.
    equalize : {"sag", "mean", "max", False}
        Cut-line spacing: even mean widths except where the surface bends too much across a strip
        (default), even mean widths, even greatest widths, or the paper's even conformal steps;
        see :func:`geometry.strips.build.build_strips`.
    min_width : float, optional
        No strip narrower, in mm, except at its tips: where strips crowd, two end side by side and
        their neighbours widen (:mod:`geometry.strips.widths`). None or 0: no minimum. The console
        and the station give :data:`geometry.strips.widths.DEFAULT_MIN_WIDTH_MM` (3 mm, for paper).
    quasi_conformal : float, optional
        Degrees: even the widths along the leaves by a quasi-conformal change of the coordinates,
        the leaves crossing at 90 plus or minus this (:mod:`geometry.strips.quasiconformal`). 0:
        conformal. None: 15 degrees with ``min_width`` and ``even_widths``, conformal otherwise
        (:func:`geometry.strips.build_strips`).
    even_widths : float, optional
        With ``min_width``: regroup the strips for even widths too, the 95th percentile of a family's
        rung widths at most this many times the 5th; a family that cannot get there at the asked count
        gets twice the cut lines (the report's ``placement_notes`` say so). None or 0: off (only the
        minimum width regroups). Default :data:`geometry.strips.widths.SPREAD_TARGET` (3).

    Returns
    -------
    summary : dict
        ``h, v, length_mm, width_mm{min,mean,max}, flatten_error_max, nonplanarity_max,
        distance_to_mesh_mm{mean,max}, coverage{h,v}, crossings`` and more (see the README of the
        strips in the issue), ``scale``, ``files`` and ``timings_s``.
    """
    say = progress or (lambda f, m: None)
    t0 = time.perf_counter()
    opts = strip_options(strips, strips_v, width, size, min_width, even_widths)
    strips, strips_v = opts["strips"], opts["strips_v"]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cmap, factor = scaled_to_size(cmap, size)
    # Every strip keeps the contract before anything is written (repaired where it would not).
    ss = checked_strips(cmap, strips, strips_v, width=width, equalize=equalize, min_width=min_width,
                        quasi_conformal=quasi_conformal, even_widths=even_widths,
                        progress=lambda f, m: say(0.7 * f, m))
    timings = dict(ss.report["timings_s"])
    t1 = time.perf_counter()
    say(0.72, "writing strips.json and strips.svg")
    atomic_write_json(out_dir / "strips.json", strips_json(ss), indent=None)
    atomic_write_text(out_dir / "strips.svg", strips_svg(ss))
    timings["write"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    say(0.8, "rendering strips.png")
    from geometry.strips import render_weave
    img = render_weave(ss)
    import cv2
    with atomic_path(out_dir / "strips.png") as tmp:
        if not cv2.imwrite(str(tmp), img[:, :, ::-1]):
            raise InputError("could not write the strips picture", path=out_dir / "strips.png")
    timings["render"] = time.perf_counter() - t1
    atomic_write_text(out_dir / "assembly.md", assembly_guide(ss))
    timings["stage_total"] = time.perf_counter() - t0
    summary = {k: v for k, v in ss.report.items() if k != "timings_s"}
    summary["scale"] = factor
    floor = min_width or MIN_CUTTABLE_MM
    narrow = narrow_strips(ss, floor)
    if narrow:
        names = ", ".join(f"{sid} {w:.2f} mm" for sid, w in narrow[:6]) + (" ..." if len(narrow) > 6 else "")
        warning = (f"{len(narrow)} of {len(ss.strips)} strips are narrower than {floor:g} mm somewhere "
                   f"({names}): too narrow to cut and weave reliably; fewer strips (or a larger --width) or a larger "
                   "--size widens them (the sag tolerance narrows strips where the surface is round)")
        log.warning(warning)
        summary.setdefault("warnings", []).append(warning)
        summary["narrow_strips"] = [{"id": sid, "min_width_mm": round(w, 3)} for sid, w in narrow]
    if opts["default_count"]:
        summary["default_count"] = (f"{DEFAULT_STRIPS} strips per family: --size was given without "
                                    "--strips or --width")
    summary["files"] = ["strips.json", "strips.svg", "strips.png", "assembly.md"]
    summary["timings_s"] = {k: round(v, 4) for k, v in timings.items()}
    say(1.0, "strips written")
    return summary
