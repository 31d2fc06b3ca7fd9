"""Synthetic strips for the fabricate tests: long thin curved bands with crossing marks.

They imitate what ``strips.json`` holds for woven strips: arcs of annuli and gently curved bands,
10-30 mm wide and 100-700 mm long, each with crossings every ``pitch`` millimetres, and quads along
the centre line (``quads2d``), all in millimetres. The geometry is analytic, so tests know the true
area of every strip.
"""
from __future__ import annotations

import math

import numpy as np


def band(centre, width, *, sid, family="h", pitch=20.0, partner="v", closed=False):
    """A strip of constant ``width`` along the polyline ``centre : (n, 2)`` (dense enough)."""
    C = np.asarray(centre, float)
    d = np.gradient(C, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    n = np.stack([-d[:, 1], d[:, 0]], axis=1)
    left, right = C + n * width / 2, C - n * width / 2
    outline = np.concatenate([right, left[::-1]])  # counter-clockwise
    seg = np.linalg.norm(np.diff(C, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    L = s[-1]
    crossings = []
    k = 0
    for sk in np.arange(pitch / 2, L - pitch / 4, pitch):
        p = np.array([np.interp(sk, s, C[:, 0]), np.interp(sk, s, C[:, 1])])
        crossings.append({"with": f"{partner}{k}", "at2d": p.tolist(), "at3d": [*p.tolist(), 0.0],
                          "over": bool(k % 2 == 0)})
        k += 1
    quads = [[right[i].tolist(), right[i + 1].tolist(), left[i + 1].tolist(), left[i].tolist()]
             for i in range(len(C) - 1)]
    return {"id": sid, "family": family, "label": sid, "closed": closed,
            "outline2d": outline.tolist(), "crossings": crossings, "quads2d": quads,
            "quads3d": [[[*q, 0.0] for q in quad] for quad in quads],
            "joins": [f"{sid}~"] if closed else [], "_length": float(L), "_width": float(width)}


def arc_strip(radius, width, sweep_deg, *, sid, start_deg=0.0, **kw):
    """An arc of an annulus: centre line a circle arc of ``radius``, swept ``sweep_deg``."""
    L = math.radians(sweep_deg) * radius
    n = max(8, int(L / 4.0))
    a = np.radians(start_deg) + np.linspace(0, math.radians(sweep_deg), n)
    return band(np.stack([radius * np.cos(a), radius * np.sin(a)], 1), width, sid=sid, **kw)


def wavy_strip(length, width, amplitude, wavelength, *, sid, **kw):
    """A gently curved band: centre line ``y = amplitude * sin(2 pi x / wavelength)``."""
    n = max(8, int(length / 4.0))
    x = np.linspace(0, length, n)
    return band(np.stack([x, amplitude * np.sin(2 * np.pi * x / wavelength)], 1), width,
                sid=sid, **kw)


def woven_set(count, *, rng, min_len=100.0, max_len=700.0, min_w=10.0, max_w=30.0):
    """``count`` strips of mixed shapes, half arcs of annuli and half wavy bands."""
    strips = []
    for i in range(count):
        L = float(rng.uniform(min_len, max_len))
        w = float(rng.uniform(min_w, max_w))
        fam = "h" if i % 2 == 0 else "v"
        other = "v" if fam == "h" else "h"
        if i % 2 == 0:
            R = float(rng.uniform(max(L / 1.2, 200.0), 1200.0))
            strips.append(arc_strip(R, w, math.degrees(L / R), sid=f"{fam}{i}", family=fam,
                                    partner=other, start_deg=float(rng.uniform(0, 360))))
        else:
            strips.append(wavy_strip(L, w, float(rng.uniform(2, 20)), float(rng.uniform(200, 600)),
                                     sid=f"{fam}{i}", family=fam, partner=other))
    return strips


def strips_document(strips):
    """The ``strips.json`` document for ``strips`` (test-only keys starting with ``_`` dropped)."""
    return {"strips": [{k: v for k, v in s.items() if not k.startswith("_")} for s in strips]}
