"""``rig foliate MESH --out DIR``: conformal map of a mesh, its report, OBJ and preview.

With ``--strips N`` (and ``--strips-v M``, ``--width MM``, ``--size MM``) it also cuts the
surface into woven strips (rig.strips_stage).
"""
from __future__ import annotations

import argparse

from rig.stages.foliate import EVEN_WIDTHS, MIN_WIDTH_MM, SIZE_MM, STRIPS, STRIPS_V, WIDTH_MM
from rig.stages.param import add_flag

from ._common import degrees_or_off, print_json, reporter


def _int_list(count):
    def parse(text):
        try:
            values = [int(x) for x in text.replace(" ", "").split(",") if x != ""]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {count} comma-separated vertex indices, got {text!r}")
        if len(values) != count:
            raise argparse.ArgumentTypeError(f"expected {count} comma-separated vertex indices, got {len(values)}")
        return values
    return parse


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "foliate", help="conformal map of a mesh (report.json, conformal.obj, conformal.png)",
        description="Map a triangle mesh (PLY, OBJ, OFF, STL) conformally by holomorphic 1-forms: "
                    "a disk onto a rectangle, an annulus onto a cylinder, a torus onto a flat "
                    "torus, higher genus and bordered surfaces by a holomorphic form with its zeros, "
                    "a sphere punctured at two points onto a cylinder.")
    p.add_argument("mesh", metavar="MESH", help="the mesh file")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--corners", type=_int_list(4), metavar="I,J,K,L",
                   help="disk: four boundary vertices (0-based) in boundary order (default: automatic)")
    p.add_argument("--punctures", type=_int_list(2), metavar="I,J",
                   help="closed genus 0: the two vertices to puncture (default: two far apart)")
    p.add_argument("--keep-largest", action="store_true",
                   help="keep only the largest connected component")
    # the strips' options are the foliate stage's declarations (rig.stages.foliate), as `rig run`'s
    add_flag(p, STRIPS, help="also cut into N strips")
    add_flag(p, STRIPS_V, help="strips in the other direction")
    add_flag(p, WIDTH_MM, help="strip width in millimetres")
    add_flag(p, SIZE_MM, help="size of the woven object in millimetres")
    add_flag(p, MIN_WIDTH_MM, default=MIN_WIDTH_MM.default)
    add_flag(p, EVEN_WIDTHS, default=EVEN_WIDTHS.default)
    p.add_argument("--quasi-conformal", type=degrees_or_off, metavar="DEG",
                   help="even the widths along the strips by a quasi-conformal map whose strips cross at 90 "
                        "plus or minus DEG degrees; 0: conformal. Default: 15 with the minimum width and even "
                        "widths (on the Kitten it takes the spread from 3.3 to 2.5 and the quads closer to the "
                        "surface), conformal otherwise")
    p.add_argument("--form", choices=("auto", "even", "uniform"), default="auto",
                   help="genus 2 and above: the holomorphic form with the most even strip widths, the most "
                        "uniform one, or auto (even on genus 2, uniform above; default)")
    p.add_argument("--keep-holes", action="store_true",
                   help="with strips: keep the surface's holes. By default a sphere with three or more holes "
                        "keeps the boundaries much longer than the rest (twice the next, up to two) and a "
                        "surface of genus 1 or more none: the rest are closed and the strips run over them, "
                        "since only a disc's, an annulus's or a closed surface's strips regroup and even out")
    p.add_argument("--json", action="store_true", help="print the report as JSON on standard output")
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.foliating import foliate

    rep = reporter(args)
    with rep.stage("foliate") as progress:
        report = foliate(args.mesh, args.out, corners=args.corners, strips=args.strips,
                         strips_v=args.strips_v, width=args.width_mm, size=args.size_mm, min_width=args.min_width_mm,
                         quasi_conformal=args.quasi_conformal, even_widths=args.even_widths,
                         keep_largest=args.keep_largest, punctures=args.punctures, form=args.form,
                         keep_holes=args.keep_holes, progress=progress)
    if args.json:
        print_json(report)
    else:
        _print_summary(report, args.out)
    return 0


def _print_summary(report, out) -> None:
    t = report["topology"]
    lines = [f"{report['mesh']}: {t['vertices']} vertices, {t['faces']} faces, genus {t['genus']}, "
             f"{t['boundaries']} boundary loop{'' if t['boundaries'] == 1 else 's'} -> case {report['case']}"]
    if "holes_filled" in report:
        lines.append(f"note: {report['holes_filled']['note']}")
    if "corners" in report:
        lines.append(f"corners {report['corners']}{' (automatic)' if report['corners_auto'] else ''}")
    if "punctures" in report:
        lines.append(f"punctured at {report['punctures']}{' (automatic)' if report['punctures_auto'] else ''}")
    if "modulus" in report:
        lines.append(f"modulus {report['modulus']:.6g}")
    if "tau" in report:
        lines.append(f"tau {report['tau'][0]:.6g} + {report['tau'][1]:.6g} i")
    if report["case"] in ("higher_genus", "bordered"):
        lines.append(f"zeros {report['zeros']} at vertices {report['zero_vertices']}")
    q = report["quality"]
    lines.append(f"quasi-conformal ratio: mean {q['qc_mean']:.4f}, 95% {q['qc_p95']:.4f}; "
                 f"holomorphic form in {report['timings_s'].get('holomorphic', 0):.2f} s")
    strips = report.get("strips")
    if isinstance(strips, dict) and "h" in strips:
        lines += _strips_lines(strips)
    elif strips is not None:
        lines.append(f"strips: {strips}")
    files = ["report.json", "conformal.obj", "conformal.png"]
    files += strips.get("files", []) if isinstance(strips, dict) else []
    lines.append(f"wrote {out}/" + ", ".join(files))
    print("\n".join(lines))


def _length(mm: float) -> str:
    return f"{mm / 1000:.2f} m" if mm >= 1000 else f"{mm:.3g} mm"


# How a family's cut lines were doubled where the asked count could not be evened (report's "refined").
_DOUBLED = {"halfway": "a line halfway between each two", "placed": "lines placed for twice the strips"}


def _spread_line(mw: dict) -> str | None:
    """How even the widths came out, per family: the widest strips (p95) over the narrowest (p5).

    None when the report has no spread (the traced leaves of genus 2 and more do not regroup).
    """
    fams = [f for f in ("h", "v") if isinstance(mw.get(f), dict) and "spread" in mw[f]]
    if not fams:
        return None
    parts = []
    for f in fams:
        doubled = _DOUBLED.get(mw[f].get("refined"))
        parts.append(f"{f} {mw[f]['spread']:.2g}" + (f" ({doubled})" if doubled else ""))
    target = mw.get("even_widths")  # where the report records the target (None: evening off)
    return ("  width spread p95/p5: " + ", ".join(parts)
            + (f" (target {target:g})" if target else ""))


def _strips_lines(s: dict) -> list:
    """The strips part of the summary: what an operator checks before laying them out."""
    pieces = s.get("pieces", {})
    n_pieces = sum(pieces.values()) if isinstance(pieces, dict) else None
    closed = s.get("closed", {})
    kinds = ", ".join(f"{f} {'loops' if closed.get(f) else 'open'}" for f in ("h", "v") if f in closed)
    weave = s.get("weave", {})
    floats = weave.get("conflicts", 0)
    out = [f"strips: {s['h']} h + {s['v']} v"
           + (f" ({n_pieces} pieces)" if n_pieces and n_pieces != s["h"] + s["v"] else "")
           + (f", {kinds}" if kinds else "")
           + f"; {_length(s['length_mm'])} in all, {s['crossings']} crossings, plain weave"
           + (f" with {floats} float{'s' if floats != 1 else ''} ({weave.get('resolution')})" if floats else "")]
    w = s["width_mm"]
    out.append(f"  width {w['min']:.3g} to {w['max']:.3g} mm, mean {w['mean']:.3g} mm")
    d = s["distance_to_mesh_mm"]
    line = (f"  off the surface: mean {d['mean']:.3g} mm, max {d['max']:.3g} mm "
            f"({100 * d['max_rel_diagonal']:.2f}% of the diagonal")
    lim = s.get("sag_limit") or {}
    tol = lim.get("tolerance_rel_diagonal")
    if tol is not None:
        line += f", tolerance {100 * tol:.2g}%"
        short = [f"{f} {lim[f]['strips_needed']}" for f in ("h", "v")
                 if isinstance(lim.get(f), dict) and lim[f].get("strips_needed", 0) > s[f]]
        if short:
            line += "; the placement keeps it with " + ", ".join(short) + " strips"
    out.append(line + ")")
    c = s["coverage"]
    out.append(f"  coverage h {100 * c['h']:.1f}%, v {100 * c['v']:.1f}% of the surface")
    fl = s.get("flattening")
    if fl:  # what is cut against the quads, the paper's creases, where it must stretch
        line = (f"  flattening: sides as written within {100 * fl['sides']['max']:.2g}% of the quads; free diagonals "
                f"{100 * fl['diagonals']['fold']['max']:.2g}% longer flat than folded (folds up to "
                f"{fl['diagonals']['fold_angle_deg']['max']:.0f} deg)")
        st = fl.get("stretched_crossings")
        if st:
            line += (f"; {st['count']} crossings ({100 * st['share']:.0f}%) need the paper stretched over "
                     f"{100 * st['threshold']:.2g}% (up to {100 * st['strain_max']:.2g}%)")
        out.append(line)
    mw = s.get("min_width")
    if mw:  # what the minimum width did, and what it could not
        still = sum(mw["narrow_rungs"].values())
        out.append(f"  min width {mw['min_width_mm']:g} mm: {mw['h']['junctions']} h and {mw['v']['junctions']} v junctions "
                   f"(strips ending in pairs, their neighbours widening); "
                   + (f"{still} of {sum(mw['rungs'].values())} inner rungs still narrower"
                      + (f", {sum(mw['narrow_rungs_beyond_tapers'].values())} of them beyond the tapered tips"
                         if "narrow_rungs_beyond_tapers" in mw else "") if still else
                      "no strip narrower but at its tips"))
        spread = _spread_line(mw)
        if spread:
            out.append(spread)
    if "marks_apart_mm" in s:
        out.append(f"  crossing marks: partners' marks at most {s['marks_apart_mm']['max']:.2g} mm apart on the surface")
    creases = {f: c for f, c in s.get("creases", {}).items() if f in "hv"}
    if creases:  # a part's sharp edges along the leaves: the cut lines follow them
        out.append("  sharp edges: " + ", ".join(f"{c['lines_on_creases']} {f} cut lines moved onto them"
                                                 for f, c in creases.items()))
    # What was done instead of what was asked (a placement that could not be used, ...).
    out += [f"  note: {note}" for note in s.get("placement_notes", [])]
    return out   # the stage's warnings (narrow strips) went to the log, on standard error
