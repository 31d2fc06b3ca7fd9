"""Writing strips: ``strips.json`` (the contract with the sheet layout) and ``strips.svg`` (true size).

``strips.json`` holds, per strip (piece), in millimetres: ``id``, ``family``, ``label``, ``closed``,
``joins``, ``quads3d``, ``quads2d`` (same quads, same corner order), ``outline2d`` (one closed
counter-clockwise polygon without the repeated first point) and ``crossings``.

``strips.svg`` shows every flattened strip once, each turned so it runs along x and placed in its own
row (nothing nested or overlapping), at true size (``width``/``height`` in mm, one user unit = 1 mm):
red is the cut outline, blue the marks to engrave or draw: a tick at both edges of every rung (where
the partner strip's edges cross), the partner's label with ``over``/``under`` at each crossing, and
the strip's own label with what it joins at each end.
"""
from __future__ import annotations

from xml.sax.saxutils import escape

import numpy as np

from .flatten_report import WRITTEN_DECIMALS

__all__ = ["strips_json", "strips_svg", "piece_pose", "assembly_guide"]


def _r(x, nd=4):
    return np.round(np.asarray(x, float), nd).tolist()


def strips_json(strip_set, *, units: str = "mm") -> dict:
    """The ``strips.json`` document of a :class:`geometry.strips.assembly.StripSet`."""
    out = []
    for s in strip_set.strips:
        q2 = s.quads2d
        rung = np.linalg.norm(q2[:, 3] - q2[:, 0], axis=1)
        ln = np.linalg.norm(0.5 * (q2[:, 1] + q2[:, 2]) - 0.5 * (q2[:, 0] + q2[:, 3]), axis=1)
        out.append({
            "id": s.id,
            "family": s.family,
            "label": s.label,
            "closed": s.closed,
            "joins": [{**j, "at2d": _r(j["at2d"]), "across": _r(j["across"])} for j in s.joins],
            "length_mm": round(float(ln.sum()), 4),
            "width_mm": round(float(rung.mean()), 4),
            # What is cut is measured as written (geometry.strips.flatten_report): 4 decimals left a tip's
            # 0.06 mm side 0.16% off its quad.
            "quads3d": _r(s.quads3d, WRITTEN_DECIMALS),
            "quads2d": _r(q2, WRITTEN_DECIMALS),
            "outline2d": _r(s.outline2d, WRITTEN_DECIMALS),
            "crossings": [{"with": c["with"], "at3d": _r(c["at3d"]), "at2d": _r(c["at2d"]), "over": c["over"]}
                          for c in s.crossings],
        })
    rep = strip_set.report
    return {"units": units, "families": {"h": rep["h"], "v": rep["v"]}, "closed": rep["closed"],
            "crossing_angle_deg": round(rep["crossing_angle_deg"], 3), "strips": out}


def piece_pose(points):
    """Rotation (unit complex) that turns a flattened strip to run along +x."""
    z = points[:, 0] + 1j * points[:, 1]
    zc = z - z.mean()
    # Principal direction: the angle of the second moment (doubled-angle average).
    m = np.sum(zc * zc)
    ang = 0.5 * np.angle(m) if abs(m) > 0 else 0.0
    return np.exp(-1j * ang)


def strips_svg(strip_set, *, margin: float = 5.0, gap: float = 4.0) -> str:
    """Every flattened strip at true size in millimetres, one per row, with marks and labels.

    Returns
    -------
    svg : str
    """
    rows = []
    y = margin
    width = 0.0
    for s in strip_set.strips:
        out = s.outline2d
        rot = piece_pose(out)

        def tf(p, rot=rot):
            # SVG's y axis points down: mirror so the strip reads as seen from its marked side.
            p = np.asarray(p, float).reshape(-1, 2)
            return np.conj((p[:, 0] + 1j * p[:, 1]) * rot)

        zo = tf(out)
        lo = complex(zo.real.min(), zo.imag.min())
        hi = complex(zo.real.max(), zo.imag.max())
        shift = complex(margin, y) - lo
        rows.append((s, rot, shift))
        width = max(width, (hi - lo).real + 2 * margin)
        y += (hi - lo).imag + gap
    height = y - gap + margin
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width:.2f}mm" height="{height:.2f}mm" '
             f'viewBox="0 0 {width:.3f} {height:.3f}">',
             '<g fill="none" stroke-linejoin="round">']
    for s, rot, shift in rows:
        def P(p, rot=rot, shift=shift):
            return np.conj((np.asarray(p, float).reshape(-1, 2) @ np.array([1, 1j])) * rot) + shift

        zo = P(s.outline2d)
        d = "M " + " L ".join(f"{z.real:.3f},{z.imag:.3f}" for z in zo) + " Z"
        parts.append(f'<path id="{escape(s.id)}" d="{d}" stroke="#d00000" stroke-width="0.15"/>')
        q = s.quads2d
        w = float(np.linalg.norm(q[:, 3] - q[:, 0], axis=1).mean()) or 1.0
        seg = float(np.median(np.linalg.norm(0.5 * (q[:, 1] + q[:, 2]) - 0.5 * (q[:, 0] + q[:, 3]), axis=1)))
        font = max(0.8, min(0.22 * w, 0.28 * seg, 6.0))
        ticks = []
        rungs = [(q[i, 0], q[i, 3]) for i in range(len(q))] + [(q[-1, 1], q[-1, 2])]
        for a, b in rungs:
            za, zb = P(a)[0], P(b)[0]
            u = zb - za
            ticks.append((za, za + 0.18 * u))
            ticks.append((zb, zb - 0.18 * u))
        dt = " ".join(f"M {a.real:.3f},{a.imag:.3f} L {b.real:.3f},{b.imag:.3f}" for a, b in ticks)
        parts.append(f'<path d="{dt}" stroke="#0030c0" stroke-width="0.15"/>')
        for c in s.crossings:
            z = P(c["at2d"])[0]
            word = "over" if c["over"] else "under"
            parts.append(f'<text x="{z.real:.3f}" y="{z.imag - 0.1 * font:.3f}" font-size="{font:.2f}" '
                         f'font-family="sans-serif" text-anchor="middle" fill="#0030c0">{escape(c["with"])}</text>')
            parts.append(f'<text x="{z.real:.3f}" y="{z.imag + 0.9 * font:.3f}" font-size="{0.8 * font:.2f}" '
                         f'font-family="sans-serif" text-anchor="middle" fill="#0030c0">{word}</text>')
        # Own label near both ends, and the join label at an end that meets another end.
        joins = {j["end"]: j["label"] for j in s.joins}
        for end, (a, b) in (("start", (q[0, 0], q[0, 3])), ("end", (q[-1, 1], q[-1, 2]))):
            za, zb = P(a)[0], P(b)[0]
            mid = 0.5 * (za + zb)
            inward = P(q[0].mean(axis=0) if end == "start" else q[-1].mean(axis=0))[0] - mid
            pos = mid + 0.3 * inward
            text = s.label if end not in joins else f"{s.label} {joins[end]}"
            parts.append(f'<text x="{pos.real:.3f}" y="{pos.imag + 0.35 * font:.3f}" font-size="{font:.2f}" '
                         f'font-family="sans-serif" text-anchor="middle" fill="#0030c0" font-weight="bold">'
                         f'{escape(text)}</text>')
    parts.append("</g></svg>")
    return "\n".join(parts) + "\n"


def _middle_out(n):
    mid = (n - 1) // 2
    order = [mid]
    for d in range(1, n):
        for i in (mid - d, mid + d):
            if 0 <= i < n:
                order.append(i)
    return order[:n]


def assembly_guide(strip_set, *, picture: str = "strips.png", pattern: str = "strips.svg") -> str:
    """An assembly guide in Markdown: what the labels mean, what to lay first, in what order to weave.

    Returns
    -------
    text : str
    """
    rep = strip_set.report
    by = {"h": [s for s in strip_set.strips if s.family == "h"], "v": [s for s in strip_set.strips if s.family == "v"]}
    closed = rep["closed"]
    lines = [
        "# Assembly guide",
        "",
        f"![the woven surface, front and back]({picture})",
        "",
        f"Cut the strips of `{pattern}` (true size, millimetres): red is the cut line, blue is drawn or "
        "engraved. Keep the blue side facing out.",
        "",
        "## What you have",
        "",
        f"- {rep['h']} **h strips** (warm colours in the picture), labelled `h0` ... `h{rep['h'] - 1}`"
        + (" - closed loops" if closed["h"] else " - they run from boundary to boundary") + ".",
        f"- {rep['v']} **v strips** (cool colours), labelled `v0` ... `v{rep['v'] - 1}`"
        + (" - closed loops" if closed["v"] else " - they run from boundary to boundary") + ".",
        f"- {rep['crossings']} crossings; the families cross at {rep['crossing_angle_deg']:.0f} degrees.",
        f"- Strip width {rep['width_mm']['min']:.1f} to {rep['width_mm']['max']:.1f} mm "
        f"(mean {rep['width_mm']['mean']:.1f}), {rep['length_mm'] / 1000:.2f} m of strip in all.",
        "",
        "## What the labels mean",
        "",
        "- Each strip carries its own label at both ends, in bold (`h3`).",
        "- A join label next to the strip label at an end (`h3 h3.J0`): that end meets the other end "
        "carrying the same join label. `J0` is the seam of a closed loop: the strip's two ends meet, so "
        "glue or tape one under the other. `h3.J1`, `h3.J2`, ...: a strip cut into pieces `h3a`, `h3b`, ... "
        "(where it would have overlapped itself when flattened): join the pieces end to end in order, "
        "rung edge to rung edge.",
        "- At every crossing the strip carries the label of the strip that crosses it there, and `over` or "
        "`under`: `v5 over` on `h3` means h3 lies on top of v5 at that mark (v5 has `h3 under` at the "
        "same place). Put the two marks on top of each other.",
        "- The short ticks at both edges of a strip show where the crossing strip's edges lie.",
        "- On laser-cut sheets (`rig layout`) a crossing is a scored line across the strip: solid where "
        "this strip goes over the partner, broken into three dashes where it goes under, with the "
        "partner's label engraved beside it (turned across the strip where marks crowd). The strip's "
        "own label is engraved once; join labels sit at the cut ends.",
        "",
        "## Order",
        "",
        "1. Lay all h strips out, blue side up (it is the outside of the surface), in order"
        + (" side by side" if not closed["h"] else "") + f": {', '.join(s.id for s in by['h'][:12])}"
        + (" ..." if len(by["h"]) > 12 else "") + ".",
        "2. Weave the v strips in the order below, starting with the middle one so the weave holds its "
        "shape from the centre outward. Each one goes alternately under and over the h strips, in the "
        "order its marks give (listed here).",
        "3. When every v strip is in, close the loops and join the pieces (labels above), then tighten the "
        "weave from the middle outward until every pair of marks lies on top of each other.",
        "",
    ]
    weave = rep.get("weave", {})
    if weave.get("conflicts"):
        who = (f"{', '.join(weave['odd_cycles'])} cross an odd number of strips" if weave.get("odd_cycles")
               else "some loops of the surface cross an odd number of strips")
        lines += [f"Note: {who}, so the alternation cannot close everywhere: {weave['resolution']} "
                  f"({weave['conflicts']} such places; the marks say which way each crossing goes).", ""]
    mw = rep.get("min_width")
    if mw and (mw["h"]["junctions"] or mw["v"]["junctions"]):
        lines += _junction_guide(mw)
    branching = rep.get("branching")
    if branching and branching.get("zeros"):
        lines += [
            "## Where strips fork",
            "",
            f"This surface has {branching['zeros']} points (the zeros of its holomorphic form) where the "
            "strips of each family fork: a strip coming in meets two going on. Strips end there with a "
            "fork label, `h.Z1`, `v.Z2`, ...: all the ends labelled `h.Z1` meet around the first fork"
            + (", each in a pointed cap: the tips of the caps meet at the fork point, and the caps of "
               "the two families lie one over the other there (no crossings to weave inside the fork)."
               if branching.get("capped") == branching["zeros"] else
               ", where a small patch of the surface stays open between them"
               + (" (the caps close it at "
                  f"{branching['capped']} of the {branching['zeros']} forks)" if branching.get("capped") else "")
               + ".")
            + " Weave the strips that end at a fork last, fitting their ends around it.",
            "",
        ]
    lines += ["## Weaving order", "", "| step | strip | crossings in order (h strip: v over/under it) |", "|---|---|---|"]
    vs = by["v"]
    order = sorted(range(len(vs)), key=lambda i: _middle_out(rep["v"]).index(vs[i].index))
    for step, i in enumerate(order, 1):
        s = vs[i]
        seq = ", ".join(f"{'over' if c['over'] else 'under'} {c['with']}" for c in s.crossings)
        lines.append(f"| {step} | {s.id} | {seq} |")
    lines.append("")
    return "\n".join(lines)


def _junction_guide(mw) -> list:
    """How to weave where strips end in pairs (geometry.strips.widths): the assembly guide's part."""
    n = mw["h"]["junctions"] + mw["v"]["junctions"]
    return [
        "## Where strips end and their neighbours widen",
        "",
        f"So that no strip is narrower than {mw['min_width_mm']:g} mm"
        + (f" and the widths stay within {mw['even_widths']:g} times each other" if mw.get("even_widths") else "")
        + f", strips end in pairs where they would crowd and begin in pairs where they would grow too wide "
        f"({n} junction{'s' if n != 1 else ''}): two neighbouring strips end side by side in pointed "
        "tips, and the strip on either side of them widens over a slanted edge to take their place (where "
        "two begin, the same read the other way). Both tips of a junction carry the same label (`v.T3`): "
        "lay them side by side, their points at the slanted edges of the widening strips, which fit "
        "against them.",
        "",
        "- A widened strip crosses each strip of the other family once where the two ending strips crossed "
        "it twice: its marks say so (one mark, one partner). Over and under still alternate along every "
        "strip, through the junction: weave it as anywhere else, following the marks.",
        "- A tip lies in the crossing where it ends, on the same side of the crossing strip as the "
        "widening strip beside it: tuck it in with that strip.",
        "",
    ]
