"""Conformal maps of triangle meshes by holomorphic 1-forms, for every topology.

==============  ===========================================================================
case            method
==============  ===========================================================================
quad            disk with four corners: harmonic ``u`` (0 and 1 on two opposite sides,
                Neumann on the others) and ``v`` likewise on the other pair; ``M du + i dv``
                with ``M = sqrt(E(v) / E(u))`` maps onto the ``M x 1`` rectangle. This is the
                restriction of the holomorphic form of the doubled quadrilateral (a torus).
annulus         harmonic ``u`` (0 and 1 on the two boundaries) and the Neumann-harmonic form
                ``theta`` with period 1 around; ``*du = lambda theta`` by the wedge system;
                ``i du - lambda theta`` maps onto a straight cylinder of period ``lambda``.
torus           tree-cotree cohomology basis, harmonic projection (one factorization for
                both classes), conjugates by the wedge-product system; periods reduced to
                the fundamental domain, the form normalised to periods ``1, tau``.
higher_genus    as the torus; of the ``2g``-dimensional real space the form whose conformal
                factor ``|zeta|^2`` is most uniform, then (genus 2 by default, any genus on
                request) the point of ``CP^(g-1)`` with the least 5-95% spread of
                ``log |zeta|``, the spread of the strips' physical widths
                (:mod:`geometry.form_choice`); its ``2g - 2`` zeros are located by
                Banchoff's index.
bordered        the double cover (closed, genus ``2g + b - 1``); of its holomorphic forms
                the reflection-symmetric ones (real along the boundary, so every boundary is
                a horizontal leaf), the most uniform over the original copy.
sphere          no holomorphic form exists: punctured at two far-apart vertices (the ends of
                a double sweep of geodesic distance) or where given, then mapped as annulus.
==============  ===========================================================================
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from .conformal_result import ConformalMap
from .cut_graph import (_edge_ids, closed_form_basis, cut_jumps, disk_cut, integrate_on_disk,
                        mesh_edges, tree_cotree)
from .double_cover import double_cover, split_boundary_chords
from .errors import InputError
from .harmonic import (closed_residual, coclosed_residual, dirichlet_harmonic, harmonic_forms,
                       mesh_operators)
from .form_choice import choose_even_form
from .holomorphic import (choose_form, conformal_factor, conjugate_matrix, conjugation_residual,
                          form_geometry, form_zeros, uniformity)
from .laplacian import cross
from .sparse_solve import backend, factor_seconds
from .topology import boundary_loops, prepare_mesh, remove_unreferenced

__all__ = ["conformal_map", "classify", "auto_corners", "auto_punctures"]


def classify(topology: dict) -> str:
    """The case of :mod:`geometry.conformal` for a connected surface's topology dict."""
    g, b = topology["genus"], topology["boundaries"]
    if b == 0:
        return "sphere" if g == 0 else ("torus" if g == 1 else "higher_genus")
    if g == 0 and b == 1:
        return "quad"
    if g == 0 and b == 2:
        return "annulus"
    return "bordered"


class _Clock:
    """Wall-clock and process CPU seconds per stage (CPU time is what a shared machine's load
    does not inflate)."""

    def __init__(self):
        self.t = {}
        self.cpu = {}
        self._t0 = time.perf_counter()
        self._c0 = time.process_time()

    def lap(self, name):
        now, cnow = time.perf_counter(), time.process_time()
        self.t[name] = self.t.get(name, 0.0) + (now - self._t0)
        self.cpu[name] = self.cpu.get(name, 0.0) + (cnow - self._c0)
        self._t0, self._c0 = now, cnow


def conformal_map(V, F, corners=None, punctures=None, form="auto") -> ConformalMap:
    """Conformal map of a connected manifold triangle mesh, by holomorphic 1-forms.

    Parameters
    ----------
    V : (n, 3) float
        Vertices.
    F : (m, 3) int
        Triangles (any consistent or inconsistent orientation; re-oriented here).
    corners : (4,) int, optional
        Disk case: four boundary vertices in boundary order (either direction). Chosen
        automatically when omitted.
    punctures : (2,) int, optional
        Sphere case: the two vertices to puncture. Chosen automatically when omitted.
    form : {"auto", "even", "uniform"}
        Higher genus: which holomorphic form maps the surface. ``"uniform"`` is the form whose
        conformal factor ``|zeta|^2`` has the least mean square relative to its mean;
        ``"even"`` starts from it and searches ``CP^(g-1)`` for the form with the smallest 5-95
        percentile range of ``log |zeta|`` (:mod:`geometry.form_choice`), the spread of the
        strips' physical widths; ``info["form_choice"]`` gives both spreads and the
        coefficients. ``"auto"`` (default) is ``"even"`` on genus 2 and ``"uniform"`` above
        (on the genus-4 Fertility the even form moves the zeros so that at 16 strips per family
        only 3 of the 6 cells around them are capped by the forking strips). Ignored for the
        other cases.

    Returns
    -------
    ConformalMap
        ``info`` carries ``topology``, ``modulus`` (quad, annulus, sphere), ``tau`` (torus),
        ``periods``, ``residuals``, ``timings_s`` and case-specific details. Vertex indices in
        it (and in ``corners``, ``zero_vertices``) refer to ``ConformalMap.V``; ``info
        ["input_vertex"]`` maps them back to the input when unused vertices were dropped.

    Raises
    ------
    InputError
        For meshes that are not connected orientable manifolds, or bad corners/punctures.
    """
    if form not in ("auto", "even", "uniform"):
        raise InputError(f"unknown form choice {form!r}; expected 'auto', 'even' or 'uniform'")
    clock = _Clock()
    factor0 = factor_seconds()
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    F, topo = prepare_mesh(V, F)
    V, F, input_vertex = remove_unreferenced(V, F)
    new_index = np.full(int(input_vertex.max()) + 1, -1, np.int64)
    new_index[input_vertex] = np.arange(len(input_vertex))
    case = classify(topo)
    clock.lap("check")

    def to_new(idx, what):
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        bad = (idx < 0) | (idx >= len(new_index))
        if bad.any() or (new_index[idx] < 0).any():
            raise InputError(f"{what} {idx.tolist()} are not vertices of the mesh "
                             f"(valid: 0 .. {len(new_index) - 1}, used by a face)")
        return new_index[idx]

    if corners is not None and case != "quad":
        raise InputError(f"corners apply to a topological disk; this mesh is {_describe(topo)}",
                         hint="leave out --corners")
    if punctures is not None and case != "sphere":
        raise InputError(f"punctures apply to a closed genus-0 surface; this mesh is {_describe(topo)}",
                         hint="leave out --punctures")
    if case == "quad":
        result = _quad(V, F, None if corners is None else to_new(corners, "corners"), clock)
    elif case == "annulus":
        result = _annulus(V, F, clock)
    elif case == "sphere":
        result = _sphere(V, F, None if punctures is None else to_new(punctures, "punctures"), clock)
    elif case == "bordered":
        result = _bordered(V, F, topo, clock)
    else:
        result = _closed(V, F, topo, case, clock, form)
    info = result.pop("info")
    info["topology"] = topo
    info["solver"] = backend()
    info["timings_s"] = {k: round(v, 4) for k, v in clock.t.items()}
    info["cpu_s"] = {k: round(v, 4) for k, v in clock.cpu.items()}
    # the sparse Cholesky factorizations, part of "holomorphic": the floor of the method
    info["timings_s"]["factor"] = round(factor_seconds() - factor0, 4)
    if len(input_vertex) != len(new_index) or not np.array_equal(input_vertex, np.arange(len(input_vertex))):
        info["input_vertex"] = input_vertex
    return ConformalMap(case=case, info=info, **result)


def _describe(topo):
    return (f"genus {topo['genus']} with {topo['boundaries']} boundary loop"
            f"{'' if topo['boundaries'] == 1 else 's'}")


# ----------------------------------------------------------------------------------------- quad

def auto_corners(V, F, loop=None):
    """Four well-spread boundary corners of a disk, in boundary order.

    Where the boundary has real corners (sharp turns) the four sharpest turns at least a tenth of
    the perimeter apart are taken. Where it is smooth (the four best turns add up to less than
    pi), the corners split the perimeter into quarters, starting at the sharpest turn.
    """
    from itertools import combinations

    if loop is None:
        loop = boundary_loops(F)[0]
    turn = _boundary_turning(V, F, loop)
    seg = np.linalg.norm(V[np.roll(loop, -1)] - V[loop], axis=1)
    arc = np.concatenate([[0], np.cumsum(seg)[:-1]])
    per = seg.sum()
    # Smooth the turning over a short window (summing it keeps a corner's total turn).
    k = max(1, len(loop) // 100)
    kernel = np.ones(2 * k + 1)
    smooth = np.convolve(np.concatenate([turn[-k:], turn, turn[:k]]), kernel, mode="valid")
    peak = np.flatnonzero((smooth >= np.roll(smooth, 1)) & (smooth >= np.roll(smooth, -1)))
    cand = peak[np.argsort(-smooth[peak])][:16]
    best, best_score = None, -np.inf
    for quad in combinations(sorted(cand.tolist(), key=lambda i: arc[i]), 4):
        gaps = np.diff(np.concatenate([arc[list(quad)], [arc[quad[0]] + per]]))
        if gaps.min() < per / 10:
            continue
        score = smooth[list(quad)].sum()
        if score > best_score:
            best, best_score = list(quad), score
    if best is None or best_score < np.pi:
        i0 = int(np.argmax(smooth))
        best = [i0]
        for q in (0.25, 0.5, 0.75):
            target = (arc[i0] + q * per) % per
            best.append(int(np.argmin(np.abs((arc - target + per / 2) % per - per / 2))))
    # Within its smoothing window, each corner sits at the sharpest single vertex.
    L = len(loop)
    best = [int((i + np.argmax(turn[(i + np.arange(-k, k + 1)) % L]) - k) % L) for i in best]
    best = sorted(best, key=lambda i: (arc[i] - arc[best[0]]) % per)
    return loop[best]


def _boundary_turning(V, F, loop):
    """Turning angle ``pi - sum of face angles`` at each vertex of a boundary loop."""
    P = V[F]
    ang = np.zeros(len(V))
    for k in range(3):
        a = P[:, (k + 1) % 3] - P[:, k]
        b = P[:, (k + 2) % 3] - P[:, k]
        cos = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
        np.add.at(ang, F[:, k], np.arccos(np.clip(cos, -1, 1)))
    return np.pi - ang[loop]


def _order_corners(loop, corners):
    pos_of = {int(v): i for i, v in enumerate(loop)}
    missing = [int(c) for c in corners if int(c) not in pos_of]
    if len(corners) != 4 or len(set(int(c) for c in corners)) != 4:
        raise InputError(f"need four distinct corner vertices, got {list(map(int, corners))}")
    if missing:
        raise InputError(f"corners {missing} are not on the boundary of the mesh",
                         hint="give four boundary vertices in boundary order (0-based), or leave "
                              "out --corners to choose them automatically")
    pos = np.array([pos_of[int(c)] for c in corners])
    rel = (pos - pos[0]) % len(loop)
    if np.all(np.diff(rel) > 0):
        return np.asarray(corners, dtype=np.int64), False
    rev = (pos[0] - pos) % len(loop)
    if np.all(np.diff(rev) > 0):
        return np.asarray(corners, dtype=np.int64)[[0, 3, 2, 1]], True
    raise InputError(f"corners {list(map(int, corners))} are not in boundary order",
                     hint="list the four corners as they come along the boundary")


def _quad(V, F, corners, clock):
    # A triangle with all three corners on one side would collapse onto a segment.
    V, F = split_boundary_chords(V, F)
    loop = boundary_loops(F)[0]
    auto = corners is None
    if auto:
        corners = auto_corners(V, F, loop)
    user_order = np.asarray(corners, dtype=np.int64)
    corners, reversed_ = _order_corners(loop, corners)
    pos = [int(np.flatnonzero(loop == c)[0]) for c in corners]
    L = len(loop)

    def side(a, b):  # loop vertices from position a to position b inclusive
        return loop[np.arange(pos[a], pos[a] + ((pos[b] - pos[a]) % L) + 1) % L]

    s1, s2, s3, s4 = side(0, 1), side(1, 2), side(2, 3), side(3, 0)
    me = mesh_edges(F)
    ops = mesh_operators(V, F, me)
    u = dirichlet_harmonic(ops, np.concatenate([s4, s2]), np.concatenate([np.zeros(len(s4)), np.ones(len(s2))]))
    v = dirichlet_harmonic(ops, np.concatenate([s1, s3]), np.concatenate([np.zeros(len(s1)), np.ones(len(s3))]))
    Eu = float(u @ (ops.L @ u))
    Ev = float(v @ (ops.L @ v))
    M = float(np.sqrt(Ev / Eu))
    phi = M * u + 1j * v
    clock.lap("holomorphic")
    scale = 1.0 if M >= 1 else 1.0 / M
    uv = scale * phi[F]
    du, dv = ops.d0 @ u, ops.d0 @ v
    fg = form_geometry(V, F, me, np.stack([du, dv], 1))
    # conjugation: n x (M grad u) against grad v
    rot = cross(fg.normal, M * fg.G[:, :, 0])
    conj = np.sqrt(np.sum(fg.area * np.sum((rot - fg.G[:, :, 1]) ** 2, 1)) /
                   np.sum(fg.area * np.sum(fg.G[:, :, 1] ** 2, 1)))
    residuals = {
        "closed": max(closed_residual(me, du), closed_residual(me, dv)),
        "harmonic": max(coclosed_residual(ops, du, skip=np.concatenate([s2, s4])),
                        coclosed_residual(ops, dv, skip=np.concatenate([s1, s3]))),
        "conjugation": float(conj),
    }
    p = phi[user_order]
    modulus = float(abs(p[1] - p[0]) / abs(p[2] - p[1]))
    clock.lap("integrate")
    info = {"modulus": modulus, "modulus_bounds": [1.0 / Eu, Ev], "corners_auto": auto,
            "corners_reversed": reversed_, "residuals": residuals,
            "form": "M du + i dv of the two harmonic side-to-side functions",
            "image": {"width": M * scale, "height": scale}}
    return {"V": V, "F": F, "uv": uv, "periods": np.zeros(0, complex), "scale": scale,
            "corners": corners, "info": info}


# ----------------------------------------------------------------------------------------- annulus

def _annulus(V, F, clock, extra=None):
    # A triangle with all three corners on one boundary would collapse onto a segment.
    V, F = split_boundary_chords(V, F)
    loops = boundary_loops(F)
    me = mesh_edges(F)
    ops = mesh_operators(V, F, me)
    A, B = loops[0], loops[1]
    u = dirichlet_harmonic(ops, np.concatenate([A, B]), np.concatenate([np.zeros(len(A)), np.ones(len(B))]))
    tc = tree_cotree(V, F, me)
    eta = closed_form_basis(F, me, tc, loops)   # period 1 around A
    theta = harmonic_forms(ops, eta, pin=int(A[0]))[:, 0]
    du = ops.d0 @ u
    fg = form_geometry(V, F, me, np.stack([du, theta], 1))
    wedge = fg.wedge()[0, 1]                    # int du ^ theta = +-1 (Stokes)
    Eu = fg.gram()[0, 0]
    lam = Eu / wedge                            # *du = lam * theta
    zeta = 1j * du - lam * theta
    clock.lap("holomorphic")
    disk = disk_cut(V, F, me, tc)
    phi = integrate_on_disk(F, me, disk, zeta)
    period = -lam
    scale = 1.0 / min(1.0, abs(period))
    uv = scale * (phi - phi.real.min())
    g_u, g_t = fg.G[:, :, 0], fg.G[:, :, 1]
    rot = cross(fg.normal, g_u)
    conj = np.sqrt(np.sum(fg.area * np.sum((rot - lam * g_t) ** 2, 1)) / np.sum(fg.area * np.sum(g_u ** 2, 1)))
    residuals = {
        "closed": max(closed_residual(me, du), closed_residual(me, theta)),
        "harmonic": max(coclosed_residual(ops, du, skip=np.concatenate([A, B])),
                        coclosed_residual(ops, theta)),
        "conjugation": float(conj),
        "stokes": float(abs(abs(wedge) - 1.0)),
    }
    clock.lap("integrate")
    info = {"modulus": float(1.0 / abs(lam)), "residuals": residuals,
            "form": "i du - lambda theta: u harmonic from one boundary (0) to the other (1)",
            "image": {"period": abs(period) * scale, "height": scale}}
    if extra:
        info.update(extra)
    return {"V": V, "F": F, "uv": uv, "periods": np.array([period * scale], complex), "scale": scale,
            "info": info}


# ----------------------------------------------------------------------------------------- sphere

def auto_punctures(V, F):
    """Two far-apart vertices: a double sweep of geodesic (edge-path) distance."""
    me = mesh_edges(F)
    E = me.E
    n = len(V)
    w = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    A = sp.coo_matrix((w, (E[:, 0], E[:, 1])), shape=(n, n)).tocsr()
    start = int(np.argmax(np.linalg.norm(V - V.mean(0), axis=1)))
    d = dijkstra(A, directed=False, indices=start)
    p = int(np.argmax(np.where(np.isfinite(d), d, -1)))
    d = dijkstra(A, directed=False, indices=p)
    q = int(np.argmax(np.where(np.isfinite(d), d, -1)))
    return np.array([p, q], dtype=np.int64)


def _sphere(V, F, punctures, clock):
    auto = punctures is None
    if auto:
        punctures = auto_punctures(V, F)
    punctures = np.asarray(punctures, dtype=np.int64).reshape(-1)
    if len(punctures) != 2 or punctures[0] == punctures[1]:
        raise InputError(f"need two distinct puncture vertices, got {punctures.tolist()}")
    star = np.isin(F, punctures).any(1)
    ring = [np.unique(F[np.isin(F, [p]).any(1)]) for p in punctures]
    if np.intersect1d(ring[0], ring[1]).size:
        raise InputError(f"puncture vertices {punctures.tolist()} are too close (their neighbourhoods touch)",
                         hint="choose two vertices at least three edges apart")
    Vp, Fp, old = remove_unreferenced(V, F[~star])
    clock.lap("check")
    extra = {"punctures": punctures, "punctures_auto": auto,
             "punctured_vertex": old}
    out = _annulus(Vp, Fp, clock, extra)
    out["info"]["form"] = "annulus map of the sphere punctured at two vertices: " + out["info"]["form"]
    return out


# ----------------------------------------------------------------------------------------- closed

def _reduce_periods(w1, w2):
    """Lattice basis with tau = w2 / w1 in the standard fundamental domain."""
    if (w2 / w1).imag < 0:
        w2 = -w2
    for _ in range(100):
        tau = w2 / w1
        k = np.round(tau.real)
        if k:
            w2 = w2 - k * w1
            tau = w2 / w1
        if abs(tau) < 1 - 1e-12:
            w1, w2 = w2, -w1
            continue
        break
    return w1, w2


def _closed(V, F, topo, case, clock, form="even"):
    me = mesh_edges(F)
    tc = tree_cotree(V, F, me)
    eta = closed_form_basis(F, me, tc)
    ops = mesh_operators(V, F, me)
    Om = harmonic_forms(ops, eta, pin=tc.root)
    fg = form_geometry(V, F, me, Om)
    Lam = conjugate_matrix(fg)
    k = Om.shape[1]
    info = {}
    if case == "torus":
        x = np.array([1.0, 0.0])
        P = (np.eye(k) + 1j * Lam) @ x          # periods along the two homology loops
        w1, w2 = _reduce_periods(P[0], P[1])
        tau = w2 / w1
        rot = np.conj(w1) / abs(w1)
        scale = 1.0 / abs(w1)
        periods = np.array([1.0, tau], complex)
        info.update({"tau": [float(tau.real), float(tau.imag)],
                     "form": "the holomorphic form (unique up to a complex factor), rotated so the "
                             "shortest period is real"})
        score = None
    else:
        x, score = choose_form(fg, Lam)
        info["uniformity"] = score
        info["form"] = ("of the 2g-dimensional space, the form with the most uniform conformal "
                        "factor |zeta|^2")
        if form == "even" or (form == "auto" and topo["genus"] == 2):
            t_choice = time.perf_counter()
            ch = choose_even_form(fg.G, Lam, fg.area, x)
            x = ch.x
            info["uniformity"] = uniformity(conformal_factor(fg.G, Lam, x), fg.area)
            info["form_choice"] = {**ch.as_info(), "seconds": round(time.perf_counter() - t_choice, 4)}
            info["form"] = ("the holomorphic form with the least spread of log|zeta| (strips of the most "
                            "even physical width), searched over CP^(g-1) from the most uniform |zeta|^2 form")
        P = (np.eye(k) + 1j * Lam) @ x
        rot = 1.0
        scale = 1.0 / np.min(np.abs(P))
        periods = scale * P
    zeta = rot * (Om @ (x + 1j * (Lam @ x)))
    clock.lap("holomorphic")
    disk = disk_cut(V, F, me, tc)
    uv = scale * integrate_on_disk(F, me, disk, zeta)
    clock.lap("integrate")
    zv, zm, _, cancelled = form_zeros(F, me, zeta.real)
    info["cancelled_extrema"] = cancelled
    clock.lap("zeros")
    info["residuals"] = {"closed": closed_residual(me, np.stack([zeta.real, zeta.imag], 1)),
                         "harmonic": coclosed_residual(ops, Om),
                         "conjugation": conjugation_residual(fg, x, Lam)}
    info["periods"] = periods
    info["expected_zeros"] = 2 * topo["genus"] - 2
    return {"V": V, "F": F, "uv": uv, "periods": periods, "scale": float(scale),
            "zero_vertices": zv, "zero_multiplicities": zm, "info": info}


# ----------------------------------------------------------------------------------------- bordered

def _bordered(V, F, topo, clock):
    V1, F1 = split_boundary_chords(V, F)
    dc = double_cover(V1, F1)
    me2 = mesh_edges(dc.F)
    tc2 = tree_cotree(dc.V, dc.F, me2)
    eta = closed_form_basis(dc.F, me2, tc2)
    ops2 = mesh_operators(dc.V, dc.F, me2)
    Om = harmonic_forms(ops2, eta, pin=tc2.root)
    fg = form_geometry(dc.V, dc.F, me2, Om)
    Lam = conjugate_matrix(fg)
    # The swap of the copies acts on the harmonic forms; keep the symmetric ones.
    N = len(dc.V)
    a, b = dc.mirror[me2.E[:, 0]], dc.mirror[me2.E[:, 1]]
    ids = _edge_ids(me2.E, N, a, b)
    sign = np.where(me2.E[ids, 0] == a, 1.0, -1.0)
    pulled = sign[:, None] * Om[ids]
    R = np.linalg.lstsq(Om, pulled, rcond=None)[0]
    U, s, _ = np.linalg.svd((np.eye(len(R)) + R) / 2)
    P = U[:, s > 0.5]
    x, score = choose_form(fg, Lam, P=P, faces=np.arange(dc.m))
    zeta2 = Om @ (x + 1j * (Lam @ x))
    clock.lap("holomorphic")
    me1 = mesh_edges(F1)
    zeta = zeta2[_edge_ids(me2.E, N, me1.E[:, 0], me1.E[:, 1])]
    disk = disk_cut(V1, F1, me1)
    phi = integrate_on_disk(F1, me1, disk, zeta)
    jumps = cut_jumps(F1, me1, phi, np.flatnonzero(disk.cut))
    periods = _distinct(jumps)
    scale = 1.0 / np.min(np.abs(periods)) if len(periods) else 1.0
    uv = scale * phi
    clock.lap("integrate")
    zv, zm, _, cancelled = form_zeros(dc.F, me2, zeta2.real)
    inside = zv < dc.n
    clock.lap("zeros")
    residuals = {"closed": closed_residual(me1, np.stack([zeta.real, zeta.imag], 1)),
                 "harmonic": coclosed_residual(ops2, Om),
                 "conjugation": conjugation_residual(fg, x, Lam),
                 "symmetry": float(np.abs(R @ R - np.eye(len(R))).max())}
    g2 = topo["genus"] * 2 + topo["boundaries"] - 1
    info = {"residuals": residuals, "uniformity": score, "periods": scale * periods,
            "double_cover": {"vertices": N, "faces": len(dc.F), "genus": g2,
                             "zeros": int(zm.sum()), "expected_zeros": 2 * g2 - 2,
                             "cancelled_extrema": cancelled},
            "split_vertices": int(len(V1) - len(V)),
            "form": "restriction of the reflection-symmetric holomorphic form of the double cover "
                    "with the most uniform |zeta|^2 on the surface; every boundary is a horizontal leaf"}
    return {"V": V1, "F": F1, "uv": uv, "periods": scale * periods, "scale": float(scale),
            "zero_vertices": zv[inside], "zero_multiplicities": zm[inside], "info": info}


def _distinct(z, tol=1e-6):
    """Distinct nonzero values up to sign, within ``tol`` relative to the largest."""
    z = np.asarray(z, complex)
    if len(z) == 0:
        return z
    big = np.abs(z).max()
    z = z[np.abs(z) > tol * max(big, 1e-300)]
    z = np.where((z.real < 0) | ((z.real == 0) & (z.imag < 0)), -z, z)
    out = []
    for v in z[np.argsort(-np.abs(z))]:
        if not any(abs(v - w) <= tol * big for w in out):
            out.append(v)
    return np.array(out[::-1], complex)
