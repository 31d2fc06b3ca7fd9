"""Isometric unfolding of quad chains, against shapes known in the plane."""
from __future__ import annotations

import numpy as np
from shapely.geometry import Polygon

from geometry.strips.flatten import flatten_chain, flatten_error, split_overlapping, strip_outline
from geometry.strips.quads import nonplanarity


def _chain_from_plane(P2):
    """Quads of a planar strip given by its two sides ``P2 : (n + 1, 2, 2)`` (side a, side b)."""
    a, b = P2[:, 0], P2[:, 1]
    return np.stack([a[:-1], a[1:], b[1:], b[:-1]], axis=1)


def _random_rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_planar_curved_strip_comes_back_up_to_a_rigid_motion():
    rng = np.random.default_rng(3)
    n = 30
    ang = np.linspace(0, 2.0, n + 1)  # an annular arc of 2 rad, radii 5 and 6
    a = np.stack([5 * np.cos(ang), 5 * np.sin(ang)], axis=1)
    b = np.stack([6 * np.cos(ang), 6 * np.sin(ang)], axis=1)
    Q2_true = _chain_from_plane(np.stack([b, a], axis=1))  # side a outside: counter-clockwise quads
    R = _random_rotation(rng)
    Q3 = np.concatenate([Q2_true, np.zeros(Q2_true.shape[:2] + (1,))], axis=2) @ R.T + rng.normal(size=3)
    Q2 = flatten_chain(Q3)
    # Compare all pairwise distances of all corners (rigid-motion invariant).
    X, Y = Q2.reshape(-1, 2), Q2_true.reshape(-1, 2)
    DX = np.linalg.norm(X[:, None] - X[None], axis=2)
    DY = np.linalg.norm(Y[:, None] - Y[None], axis=2)
    assert np.abs(DX - DY).max() < 1e-9
    sides, all6 = flatten_error(Q3, Q2)
    assert sides.max() < 1e-12 and all6.max() < 1e-9
    # Consecutive quads share their rung exactly.
    assert np.abs(Q2[1:, [0, 3]] - Q2[:-1, [1, 2]]).max() < 1e-12


def test_nonplanar_quad_keeps_sides_and_fold_and_reports_the_other_diagonal():
    h = 0.1
    Q3 = np.array([[[0, 0, 0], [1, 0, h], [1, 1, 0], [0, 1, h]]], float)
    assert nonplanarity(Q3)[0 ] > 0.05
    Q2 = flatten_chain(Q3)
    sides, all6 = flatten_error(Q3, Q2)
    assert sides.max() < 1e-12
    d3 = np.linalg.norm(Q3[0, 1] - Q3[0, 3])  # both diagonals have equal length; 0-2 is the fold
    d2_fold = np.linalg.norm(Q2[0, 2] - Q2[0, 0])
    d2_other = np.linalg.norm(Q2[0, 3] - Q2[0, 1])
    assert abs(d2_fold - np.linalg.norm(Q3[0, 2] - Q3[0, 0])) < 1e-12
    assert abs(all6[0] - abs(d2_other - d3) / d3) < 1e-12 and all6[0] > 1e-3
    planar = Q3.copy()
    planar[:, :, 2] = 0
    assert nonplanarity(planar)[0] == 0


def test_outline_is_counter_clockwise_without_repeated_point():
    ang = np.linspace(0, 1.0, 9)
    a = np.stack([3 * np.cos(ang), 3 * np.sin(ang)], 1)
    b = np.stack([4 * np.cos(ang), 4 * np.sin(ang)], 1)
    Q2 = _chain_from_plane(np.stack([b, a], axis=1))
    out = strip_outline(Q2)
    assert len(out) == 2 * 9
    assert not np.allclose(out[0], out[-1])
    poly = Polygon(out)
    assert poly.is_valid and poly.exterior.is_ccw
    true_area = 0.5 * 1.0 * (16 - 9) * (np.sin(1 / 8) / (1 / 8))  # a polygonal arc band
    assert abs(poly.area - true_area) < 1e-3 * true_area


def test_a_strip_that_winds_over_itself_is_split_into_simple_pieces():
    ang = np.linspace(0, 3.5 * np.pi, 71)  # a flat spiral band turning 1.75 times: it overlaps
    ra, rb = 5.0 + 0.05 * ang, 5.6 + 0.05 * ang
    Q2 = _chain_from_plane(np.stack([np.stack([rb * np.cos(ang), rb * np.sin(ang)], 1),
                                     np.stack([ra * np.cos(ang), ra * np.sin(ang)], 1)], axis=1))
    assert not Polygon(strip_outline(Q2)).is_valid
    cuts = split_overlapping(Q2)
    assert cuts
    bounds = [0] + cuts + [len(Q2)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        assert _written_simple(Q2[a:b])
    # Each piece is as long as it can be: adding the next quad would overlap, as written (rounded as
    # strips.json rounds it: there the 40th quad's corner lands on the first rung).
    for a, b in zip(bounds[:-2], bounds[1:-1]):
        assert not _written_simple(Q2[a:b + 1])
    # Only allowed cut points are used.
    allowed = np.arange(0, len(Q2), 5)
    cuts = split_overlapping(Q2, allowed=allowed)
    assert cuts and all(c % 5 == 0 for c in cuts)
    # A full flat ring, opened: its ends touch, which a clearance counts as overlap.
    ang = np.linspace(0, 2 * np.pi, 41)
    ring = _chain_from_plane(np.stack([np.stack([4 * np.cos(ang), 4 * np.sin(ang)], 1),
                                       np.stack([3 * np.cos(ang), 3 * np.sin(ang)], 1)], axis=1))
    assert len(split_overlapping(ring, clearance=0.02)) == 1
    assert split_overlapping(ring[:30], clearance=0.02) == []


def _written_simple(Q2):
    """The piece's outline as strips.json writes it (6 decimals) is a simple polygon: shapely's own
    verdict, not the code's."""
    poly = Polygon(np.round(strip_outline(Q2), 6))
    return poly.is_valid and poly.exterior.is_simple and poly.area > 0


def _spiral():
    ang = np.linspace(0, 3.5 * np.pi, 71)  # a flat spiral band turning 1.75 times: it overlaps
    ra, rb = 5.0 + 0.05 * ang, 5.6 + 0.05 * ang
    return _chain_from_plane(np.stack([np.stack([rb * np.cos(ang), rb * np.sin(ang)], 1),
                                       np.stack([ra * np.cos(ang), ra * np.sin(ang)], 1)], axis=1))


def test_split_first_piece_does_not_overlap_when_the_first_allowed_cut_is_past_the_fold():
    """The spiral overlaps from its 40th quad on; the only allowed cut is at 50. Every piece must
    still be simple (it was not: the first piece, 0 to 50, came back overlapping)."""
    Q2 = _spiral()
    cuts = split_overlapping(Q2, allowed=[50])
    bounds = [0] + cuts + [len(Q2)]
    assert all(_written_simple(Q2[a:b]) for a, b in zip(bounds[:-1], bounds[1:])), bounds


def test_split_a_band_with_no_allowed_cut_is_still_cut():
    """A band that overlaps itself and holds no allowed cut (a crossing cell longer than a turn)
    is cut inside it rather than left whole and overlapping."""
    Q2 = _spiral()
    for allowed in ([], [0], [len(Q2)]):
        cuts = split_overlapping(Q2, allowed=allowed)
        assert cuts, allowed
        bounds = [0] + cuts + [len(Q2)]
        assert all(_written_simple(Q2[a:b]) for a, b in zip(bounds[:-1], bounds[1:])), (allowed, bounds)


def test_a_strip_starting_in_a_point_flattens_exactly():
    # A cap at a zero starts in a triangle: its first rung is a point (p0 = p3).
    rng = np.random.default_rng(3)
    tip = rng.normal(size=3)
    Q = np.array([[tip, tip + [1.0, 0.2, 0.1], tip + [0.9, 1.1, 0.3], tip],
                  [tip + [1.0, 0.2, 0.1], tip + [2.0, 0.1, 0.4], tip + [2.1, 1.0, 0.2], tip + [0.9, 1.1, 0.3]]])
    Q2 = flatten_chain(Q, np.array([True, False]))
    sides, _ = flatten_error(Q, Q2)
    assert np.isfinite(Q2).all() and sides.max() < 1e-12
    assert np.allclose(Q2[0, 0], Q2[0, 3]) and np.allclose(Q2[0, [1, 2]], Q2[1, [0, 3]])
    assert Polygon(strip_outline(Q2)).is_valid
