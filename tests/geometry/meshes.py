"""Irregular test meshes with known conformal invariants, built in code.

Each builder triangulates a jittered grid in a parameter square (random diagonal per cell, interior
nodes moved by up to a quarter cell), so the triangulation is irregular and not aligned with the
conformal coordinates; periodic directions wrap around. Randomness comes in as ``rng``.

Analytic truths (the tests' reference, independent of the code under test):
- flat a x b rectangle, and the same rectangle bent isometrically onto a cylinder: modulus a / b;
- flat annulus r < R: ln(R / r) / (2 pi);
- truncated cone of half-angle beta between slant radii rho1 < rho2: ln(rho2/rho1) / (2 pi sin beta);
- torus of revolution R > r: tau = i sqrt(R^2 - r^2) / r (or its reciprocal, whichever is >= 1);
- a closed genus-2 surface: 2 zeros of any holomorphic 1-form.
"""
from __future__ import annotations

import numpy as np


def param_grid(nu, nv, *, periodic_u=False, periodic_v=False, jitter=0.25, rng=None, diag=None):
    """Jittered triangulated grid in ``[0, 1]^2``.

    ``diag : (nu, nv) bool``, optional, picks each cell's diagonal (True: corner 00 to 11);
    random by default.

    Returns
    -------
    S : (k, 2) float
        Parameter coordinates of the nodes (periodic directions exclude the value 1).
    F : (m, 3) int
        Counter-clockwise triangles (in the parameter plane).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    ku = nu if periodic_u else nu + 1
    kv = nv if periodic_v else nv + 1
    i, j = np.meshgrid(np.arange(ku), np.arange(kv), indexing="ij")
    s = i.astype(float)
    t = j.astype(float)
    du = rng.uniform(-jitter, jitter, s.shape)
    dv = rng.uniform(-jitter, jitter, t.shape)
    if not periodic_u:  # boundary nodes slide only along their boundary
        du[0, :] = du[-1, :] = 0
    if not periodic_v:
        dv[:, 0] = dv[:, -1] = 0
    S = np.stack([((s + du) / nu).ravel(), ((t + dv) / nv).ravel()], axis=1)
    ci, cj = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    ci, cj = ci.ravel(), cj.ravel()

    def node(a, b):
        return (a % ku) * kv + (b % kv)

    v00, v10 = node(ci, cj), node(ci + 1, cj)
    v01, v11 = node(ci, cj + 1), node(ci + 1, cj + 1)
    diag = rng.random(len(ci)) < 0.5 if diag is None else np.asarray(diag, bool).ravel()
    t1 = np.where(diag[:, None], np.stack([v00, v10, v11], 1), np.stack([v00, v10, v01], 1))
    t2 = np.where(diag[:, None], np.stack([v00, v11, v01], 1), np.stack([v10, v11, v01], 1))
    return S, np.concatenate([t1, t2]).astype(np.int64)


def _counts(n_vertices, aspect):
    """Grid counts (nu, nv) with about n_vertices nodes and cells of aspect ~1 for a domain aspect."""
    nv = max(3, int(round(np.sqrt(n_vertices / aspect))))
    nu = max(3, int(round(n_vertices / nv)))
    return nu, nv


def flat_rectangle(a=2.0, b=1.0, n_vertices=2000, rng=None):
    """Flat ``a x b`` rectangle; corners (0,0), (a,0), (a,b), (0,b) are returned in boundary order."""
    nu, nv = _counts(n_vertices, a / b)
    S, F = param_grid(nu, nv, rng=rng)
    V = np.stack([S[:, 0] * a, S[:, 1] * b, np.zeros(len(S))], axis=1)
    return V, F, _rect_corners(nu, nv)


def _rect_corners(nu, nv):
    kv = nv + 1
    return np.array([0, nu * kv, nu * kv + nv, nv], dtype=np.int64)


def bent_rectangle(a=2.0, b=1.0, radius=None, n_vertices=2000, rng=None):
    """The ``a x b`` rectangle bent isometrically onto a cylinder (side ``a`` wraps half way)."""
    V, F, corners = flat_rectangle(a, b, n_vertices, rng)
    radius = a / np.pi if radius is None else radius
    theta = V[:, 0] / radius
    W = np.stack([radius * np.sin(theta), V[:, 1], radius * (1 - np.cos(theta))], axis=1)
    return W, F, corners


def flat_annulus(r=1.0, R=3.0, n_vertices=2000, rng=None):
    """Flat annulus of radii r < R; modulus ln(R/r)/(2 pi)."""
    aspect = 2 * np.pi / np.log(R / r)
    nu, nv = _counts(n_vertices, aspect)
    S, F = param_grid(nu, nv, periodic_u=True, rng=rng)
    theta = 2 * np.pi * S[:, 0]
    rho = r * np.exp(S[:, 1] * np.log(R / r))
    V = np.stack([rho * np.cos(theta), rho * np.sin(theta), np.zeros(len(S))], axis=1)
    return V, F[:, ::-1].copy()  # (theta, rho) turns clockwise: flip so normals are +z


def cone(rho1=1.0, rho2=3.0, beta=np.pi / 6, n_vertices=2000, rng=None):
    """Truncated cone of half-angle beta between slant radii rho1 < rho2."""
    aspect = 2 * np.pi * np.sin(beta) / np.log(rho2 / rho1)
    nu, nv = _counts(n_vertices, aspect)
    S, F = param_grid(nu, nv, periodic_u=True, rng=rng)
    theta = 2 * np.pi * S[:, 0]
    rho = rho1 * np.exp(S[:, 1] * np.log(rho2 / rho1))
    V = np.stack([rho * np.sin(beta) * np.cos(theta), rho * np.sin(beta) * np.sin(theta),
                  rho * np.cos(beta)], axis=1)
    return V, F[:, ::-1].copy()


def torus(R=3.0, r=1.0, n_vertices=2000, rng=None):
    """Torus of revolution; tau = i sqrt(R^2 - r^2) / r up to the modular group."""
    # The conformal length of the meridian direction: the angle phi (around the tube) maps to
    # the conformal coordinate int r / (R + r cos phi) dphi; sample it evenly in that coordinate.
    nu, nv = _counts(n_vertices, R / r)
    S, F = param_grid(nu, nv, periodic_u=True, periodic_v=True, rng=rng)
    theta = 2 * np.pi * S[:, 0]
    phi = _uniform_meridian(S[:, 1], R, r)
    V = np.stack([(R + r * np.cos(phi)) * np.cos(theta), (R + r * np.cos(phi)) * np.sin(theta),
                  r * np.sin(phi)], axis=1)
    return V, F


def _uniform_meridian(t, R, r):
    """phi(t) with d(conformal)/dphi = r / (R + r cos phi) spread evenly over t in [0, 1)."""
    phi = np.linspace(-np.pi, np.pi, 4097)
    w = r / (R + r * np.cos(phi))
    c = np.concatenate([[0], np.cumsum((w[1:] + w[:-1]) / 2 * np.diff(phi))])
    return np.interp(t * c[-1], c, phi)


def torus_tau(R, r):
    """Analytic period ratio of a torus of revolution, in the fundamental domain (|tau| >= 1)."""
    t = np.sqrt(R * R - r * r) / r
    return complex(0, max(t, 1 / t))


def square_ring(R=3.0, a=0.6, b=0.08, nu=200, n_a=24, n_b=6, rng=None):
    """A ring of rectangular section (a washer, a mechanical part): genus 1, its four edges sharp.

    The section is ``2a`` wide (radially) and ``2b`` high, around a circle of radius ``R``; ``n_a``
    (``n_b``) grid rows per wide (narrow) side, and the nodes of the four corner rows lie on the
    edges exactly (the others jittered as in :func:`param_grid`). By symmetry the edges are four
    circles of the ring: leaves of the foliation round the ring.

    Returns
    -------
    V, F
    corners : (4,) float
        The section parameter of each edge, in ``[0, 1)``.
    """
    nv = 2 * (n_a + n_b)
    S, F = param_grid(nu, nv, periodic_u=True, periodic_v=True, rng=rng)
    rows = np.array([0, n_a, n_a + n_b, 2 * n_a + n_b])
    G = S.reshape(nu, nv, 2)
    G[:, rows, 1] = rows / nv  # the corner rows on the edges
    theta = 2 * np.pi * S[:, 0]
    # Section parameter to the section's perimeter: each side its share of the rows.
    knots = np.concatenate([rows, [nv]]) / nv
    x = np.interp(S[:, 1], knots, [-a, a, a, -a, -a])
    z = np.interp(S[:, 1], knots, [-b, -b, b, b, -b])
    V = np.stack([(R + x) * np.cos(theta), (R + x) * np.sin(theta), z], axis=1)
    return V, F, rows / nv


def swept_frame(a=0.5, b=0.25, p=8.0, R=3.0, Ry=2.0, nu=400, n_a=20, n_b=10, on_edges=True, rng=None):
    """A frame of rectangular section swept round a rounded square: a mechanical genus-1 part that
    is not of revolution, its four edges sharp.

    The path is the superellipse ``|x / R|^p + |y / Ry|^p = 1``; the section is ``2a`` wide (in
    the path's plane) and ``2b`` high, with ``n_a`` (``n_b``) grid rows per wide (narrow) side and
    the corner rows on the edges, as :func:`square_ring` (``on_edges=False``: jittered like the
    rest, so faces cut the corners as a scan's do). Its edges run round the frame, along one
    family's leaves, but not along its levels: where the path turns, the conformal coordinate
    across the section shifts.

    Returns
    -------
    V, F
    """
    nv = 2 * (n_a + n_b)
    S, F = param_grid(nu, nv, periodic_u=True, periodic_v=True, rng=rng)
    rows = np.array([0, n_a, n_a + n_b, 2 * n_a + n_b])
    if on_edges:
        G = S.reshape(nu, nv, 2)
        G[:, rows, 1] = rows / nv
    u = 2 * np.pi * S[:, 0]
    c, s_ = np.cos(u), np.sin(u)
    P = np.stack([R * np.sign(c) * np.abs(c) ** (2 / p), Ry * np.sign(s_) * np.abs(s_) ** (2 / p)], axis=1)
    # The outward normal of the path in its plane: from the superellipse's gradient.
    g = np.stack([np.sign(P[:, 0]) * np.abs(P[:, 0] / R) ** (p - 1) / R,
                  np.sign(P[:, 1]) * np.abs(P[:, 1] / Ry) ** (p - 1) / Ry], axis=1)
    g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
    knots = np.concatenate([rows, [nv]]) / nv
    x = np.interp(S[:, 1], knots, [-a, a, a, -a, -a])
    z = np.interp(S[:, 1], knots, [-b, -b, b, b, -b])
    V = np.stack([P[:, 0] + x * g[:, 0], P[:, 1] + x * g[:, 1], z], axis=1)
    return V, F


def holed_block(a=2.0, b=1.0, c=0.5, t=0.2, h=0.1, nz=4, rng=None):
    """A plate ``2a x 2b x 2t`` with a square hole ``2c x 2c`` through it: a mechanical part of
    genus 1 with sharp edges, not of revolution (its rims turn square corners round the hole and
    the plate's outline), triangulated on grids of step ``h`` (``nz`` rows on each wall), the
    diagonals random.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    xs = np.round(np.arange(-a, a + h / 2, h), 12)
    ys = np.round(np.arange(-b, b + h / 2, h), 12)
    zs = np.linspace(-t, t, nz + 1)
    quads = []
    for z in (-t, t):  # the two faces, the hole's cells left out
        for x0, x1 in zip(xs[:-1], xs[1:]):
            for y0, y1 in zip(ys[:-1], ys[1:]):
                if -c <= x0 and x1 <= c and -c <= y0 and y1 <= c:
                    continue
                quads.append([(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)])

    def walls(u, v, fixed, axis):  # a wall where coordinate ``axis`` is ``fixed``, over u (a line) and z
        for u0, u1 in zip(u[:-1], u[1:]):
            for z0, z1 in zip(zs[:-1], zs[1:]):
                pts = []
                for uu, zz in ((u0, z0), (u1, z0), (u1, z1), (u0, z1)):
                    p = [0.0, 0.0, zz]
                    p[axis], p[1 - axis] = fixed, uu
                    pts.append(tuple(p))
                quads.append(pts)

    cs = np.round(np.arange(-c, c + h / 2, h), 12)
    for fixed in (-a, a):
        walls(ys, None, fixed, 0)
    for fixed in (-b, b):
        walls(xs, None, fixed, 1)
    for fixed in (-c, c):
        walls(cs, None, fixed, 0)
        walls(cs, None, fixed, 1)
    P = np.array(quads, float).reshape(-1, 3)
    key = np.round(P / (h * 1e-3)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    V = P[first]
    Q = inverse.reshape(-1, 4)
    d = rng.random(len(Q)) < 0.5
    F = np.concatenate([np.where(d[:, None], Q[:, [0, 1, 2]], Q[:, [0, 1, 3]]),
                        np.where(d[:, None], Q[:, [0, 2, 3]], Q[:, [1, 2, 3]])])
    from geometry.topology import orient_faces  # noqa: PLC0415
    return V, orient_faces(F, V)[0]


def double_plate(nx=60, ny=30, holes=((12, 27, 8, 22), (33, 48, 8, 22)), thickness=0.3, rng=None):
    """Closed surface of genus ``len(holes)``: a plate with rectangular holes, doubled.

    The top and bottom sheets z = +-h(x, y) meet along every boundary of the holed plate, with
    h vanishing there like the square root of the distance to the boundary (a rounded rim).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    kv = ny + 1
    inside = np.zeros((nx, ny), bool)
    for x0, x1, y0, y1 in holes:
        inside[x0:x1, y0:y1] = True
    # Rim nodes: corners of kept cells that also touch a removed cell or the outside.
    kept = np.pad(~inside, 1, constant_values=False)
    touches_kept = kept[:-1, :-1] | kept[1:, :-1] | kept[:-1, 1:] | kept[1:, 1:]
    touches_gone = ~kept[:-1, :-1] | ~kept[1:, :-1] | ~kept[:-1, 1:] | ~kept[1:, 1:]
    rim_node = touches_kept & touches_gone  # (nx+1, ny+1)
    # A diagonal joining two rim nodes would be an interior edge with both ends on the boundary,
    # which doubles into a non-manifold edge: take the other diagonal there.
    diag = rng.random((nx, ny)) < 0.5
    d00_11 = rim_node[:-1, :-1] & rim_node[1:, 1:]
    d10_01 = rim_node[1:, :-1] & rim_node[:-1, 1:]
    diag = np.where(d00_11 & ~d10_01, False, np.where(d10_01 & ~d00_11, True, diag))
    S, F = param_grid(nx, ny, jitter=0.2, rng=rng, diag=diag)
    cell = np.concatenate([inside.ravel(), inside.ravel()])
    F = F[~cell]
    # Re-pin the hole-boundary nodes to the grid so the rim is straight, then double.
    ii, jj = np.divmod(np.arange(len(S)), kv)
    X = np.stack([ii / nx * 2.0, jj / ny * 1.0], 1)
    Xj = S * np.array([2.0, 1.0])
    used = np.unique(F)
    from geometry.topology import boundary_loops  # noqa: PLC0415 - test helper only
    rim = np.concatenate(boundary_loops(F))
    P = Xj.copy()
    P[rim] = X[rim]
    # Distance to the rim in grid units, by brute force on the (small) rim set.
    d = np.min(np.linalg.norm(P[:, None, :] - P[None, rim, :], axis=2), axis=1)
    h = thickness * np.sqrt(d / d.max())
    n = len(S)
    top = np.concatenate([P, h[:, None]], 1)
    bot = np.concatenate([P, -h[:, None]], 1)
    V = np.concatenate([top, bot])
    is_rim = np.zeros(n, bool)
    is_rim[rim] = True
    bmap = np.where(is_rim, np.arange(n), np.arange(n) + n)  # bottom uses the rim nodes of top
    Fb = bmap[F][:, ::-1]
    Fall = np.concatenate([F, Fb])
    from geometry.topology import remove_unreferenced  # noqa: PLC0415
    V, Fall, _ = remove_unreferenced(V, Fall)
    del used
    return V, Fall


def holed_plate(nx=40, ny=20, holes=((8, 16, 6, 14), (24, 32, 6, 14)), rng=None):
    """Flat 2 x 1 plate with rectangular holes (cells removed): genus 0, ``1 + len(holes)`` boundaries."""
    rng = np.random.default_rng(0) if rng is None else rng
    S, F = param_grid(nx, ny, jitter=0.2, rng=rng)
    inside = np.zeros((nx, ny), bool)
    for x0, x1, y0, y1 in holes:
        inside[x0:x1, y0:y1] = True
    F = F[~np.concatenate([inside.ravel(), inside.ravel()])]
    V = np.stack([S[:, 0] * 2.0, S[:, 1], np.zeros(len(S))], 1)
    from geometry.topology import remove_unreferenced  # noqa: PLC0415
    V, F, _ = remove_unreferenced(V, F)
    return V, F


def icosphere(subdivisions=3, jitter=0.2, rng=None):
    """Unit sphere from a subdivided icosahedron with vertices jittered along the surface."""
    rng = np.random.default_rng(0) if rng is None else rng
    p = (1 + 5 ** 0.5) / 2
    V = np.array([[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p],
                  [0, -1, -p], [0, 1, -p], [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]], float)
    F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    for _ in range(subdivisions):
        E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(E, axis=0, return_inverse=True)
        mid = len(V) + inv.reshape(3, -1).T
        V = np.concatenate([V, (V[uniq[:, 0]] + V[uniq[:, 1]]) / 2])
        V /= np.linalg.norm(V, axis=1, keepdims=True)
        a, b, c = F.T
        ab, bc, ca = mid.T
        F = np.concatenate([np.stack([a, ab, ca], 1), np.stack([b, bc, ab], 1),
                            np.stack([c, ca, bc], 1), np.stack([ab, bc, ca], 1)])
    edge = np.mean(np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1))
    V = V + rng.uniform(-jitter, jitter, V.shape) * edge
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    return V, F.astype(np.int64)


def dumbbell(length=2.0, neck=0.25, subdivisions=4, jitter=0.1, rng=None):
    """A closed genus-0 dumbbell: two bulbs on a thin neck (long thin parts, where strips crowd).

    The jittered icosphere with ``(x, y, z) -> (x s(z), y s(z), length z)``,
    ``s(z) = neck + (1 - neck) sin^2(pi z)``: the bulbs' girth is that of the unit sphere at
    ``|z| = 1/2``, the neck's ``neck`` times it at ``z = 0``.
    """
    V, F = icosphere(subdivisions, jitter=jitter, rng=rng)
    sz = neck + (1 - neck) * np.sin(np.pi * V[:, 2]) ** 2
    return np.stack([V[:, 0] * sz, V[:, 1] * sz, length * V[:, 2]], axis=1), F


def cut_hole(V, F, centre, radius):
    """The mesh with the faces whose centroids lie within ``radius`` of ``centre`` removed (one
    more boundary where the disk is inside the surface)."""
    c = np.asarray(V)[np.asarray(F)].mean(axis=1)
    keep = np.linalg.norm(c - np.asarray(centre, float), axis=1) > radius
    from geometry.topology import remove_unreferenced  # noqa: PLC0415
    V2, F2, _ = remove_unreferenced(np.asarray(V, float), np.asarray(F)[keep])
    return V2, F2
