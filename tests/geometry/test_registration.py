"""Registration of turntable views: prior, pairwise ICP, pose graph, gating, errors."""
from __future__ import annotations

import numpy as np
import pytest

from geometry.cloud_filter import filter_view
from geometry.errors import InputError
from geometry.registration import (candidate_pairs, prior_icp, prior_information, register_views,
                                   rotation_angle)

from . import virtual_scan as vs

RAYS = dict(width=220, height=220, f=440.0)
VOXEL = 0.6


def _filtered(mesh, *, seed, views=8, elevations=(30.0,), angle_error_deg=2.0):
    V, F = mesh
    scans, _ = vs.scan(V, F, views=views, rng=np.random.default_rng(seed), elevations_deg=elevations,
                       angle_error_deg=angle_error_deg, **RAYS)
    return [filter_view(s, voxel=VOXEL, camera=s["camera"]) for s in scans], scans


def _truth(scan):
    T = np.eye(4)
    T[:3, :3] = vs.rot_z(-scan["angle_error"])  # undoes the error the scanner stored
    return T


def _point_error(view, pose, truth):
    P = view["points"]
    return float(np.sqrt(np.mean(np.sum((P @ pose[:3, :3].T + pose[:3, 3] - P @ truth[:3, :3].T
                                         - truth[:3, 3]) ** 2, axis=1))))


@pytest.fixture(scope="module")
def ring_views():
    # an exact torus of revolution, tilted: the case where plain ICP slides along the symmetry
    mesh = vs.on_turntable(vs.torus(bump=0.0))
    views, scans = _filtered(mesh, seed=11)
    return views, scans, mesh


def _surface_error(views, poses, mesh):
    """Mean distance of the registered points to the true surface, per view."""
    return [float(vs.distances_to(*mesh, v["points"] @ T[:3, :3].T + T[:3, 3]).mean())
            for v, T in zip(views, poses)]


def _surface_error_in_gauge(views, poses, mesh, scans):
    return _surface_error(views, poses, vs.in_gauge(mesh, scans))


def test_rotation_angle():
    T = np.eye(4)
    T[:3, :3] = vs.rot_z(0.3)
    assert rotation_angle(T) == pytest.approx(0.3)
    assert rotation_angle(np.eye(4)) == 0.0


def test_candidate_pairs_close_the_ring():
    pairs = candidate_pairs(8)
    assert (0, 7, True) in pairs and (1, 0, False) in pairs and (2, 0, True) in pairs
    assert len(pairs) == 16
    assert candidate_pairs(2) == [(1, 0, False)]


def test_turntable_errors_are_corrected_on_a_surface_of_revolution(ring_views):
    views, scans, mesh = ring_views
    priors = np.stack([np.eye(4)] * len(views))
    poses, report = register_views(views, priors, voxel=VOXEL)
    before = _surface_error(views, priors, mesh)
    after = _surface_error_in_gauge(views, poses, mesh, scans)
    assert max(before) > 0.2  # errors up to 2 degrees put points off the surface
    # (rotations about the torus's own axis are invisible, so compare with the surface, not the
    # true poses) down to the noise: 0.03 mm along the ray, averaged in voxels
    assert max(after) < 0.04, after
    assert all(p["status"] == "accepted" for p in report["pairs"])
    assert report["rmse_mm"] < 0.05


def test_prior_keeps_the_pose_where_the_geometry_cannot(ring_views):
    """On a torus of revolution a rotation about its own axis is invisible: without the prior the
    solve is free to slide along it, with it the correction stays at the turntable pose."""
    views, scans, _ = ring_views
    a, b = views[2], views[1]
    prior = prior_information((0.5, 0.5, 2.0), 1.0)
    delta, fitness, rmse, info = prior_icp(a, b, max_distance=2 * VOXEL, tukey=VOXEL, prior_info=prior)
    truth = np.linalg.inv(_truth(scans[1])) @ _truth(scans[2])
    assert _point_error(a, delta, truth) < 0.1
    # the information matrix says so: one direction (the torus's own axis) is nearly blind
    w = np.linalg.eigvalsh(info)
    assert w[0] < 1e-3 * w[-1]


def test_gate_rejects_runaway_corrections(ring_views):
    views, _, _ = ring_views
    priors = np.stack([np.eye(4)] * len(views))
    _, report = register_views(views, priors, voxel=VOXEL, max_angle_deg=0.05)
    # the true errors are up to 2 degrees: a gate of 0.05 degrees rejects most pairs
    assert sum(p["status"] == "gated" for p in report["pairs"]) >= 8


def test_views_that_do_not_overlap_are_named():
    views, _ = _filtered(vs.on_turntable(vs.blob()), seed=12, views=8)
    # keep views 0 and 4 only: opposite sides of the blob, hardly anything in common
    with pytest.raises(InputError, match=r"view 01 and view 00 \(overlap \d+%\)"):
        register_views([views[0], views[4]], np.stack([np.eye(4)] * 2), voxel=VOXEL, min_overlap=0.3)


def test_calibrated_views_that_do_not_overlap_stay_on_their_poses():
    """Poses of a calibrated turntable (here exact): views too far apart to refine are kept where
    the turntable put them, on the true surface, and the report says which and the overlap; a
    group of views that does overlap is still registered within itself."""
    mesh = vs.on_turntable(vs.blob())
    views, scans = _filtered(mesh, seed=12, views=8, angle_error_deg=0.0)
    priors = np.stack([np.eye(4)] * 3)
    # 0 and 4: opposite sides of the blob; 1 is next to 0
    chosen = [views[0], views[4], views[1]]
    with pytest.raises(InputError, match="do not overlap enough"):
        register_views(chosen[:2], priors[:2], voxel=VOXEL, min_overlap=0.3)
    poses, report = register_views(chosen[:2], priors[:2], voxel=VOXEL, min_overlap=0.3, calibrated=True)
    assert np.allclose(poses, priors[:2], atol=1e-9)
    assert report["unrefined"] == [[0], [1]]
    [warning] = report["warnings"]
    [pair] = report["pairs"]
    assert pair["status"] == "no overlap" and f"overlap {100 * pair['overlap']:.0f}%" in warning
    assert "every view is merged on its turntable pose" in warning and "at least 30%" in warning
    truth = vs.in_gauge(mesh, [scans[0], scans[4]])
    assert max(_surface_error(chosen[:2], poses, truth)) < 0.05
    # three views: 0 and 1 overlap and register; 4 stays on its pose
    poses, report = register_views(chosen, priors, voxel=VOXEL, min_overlap=0.3, calibrated=True,
                                   pairs=[(1, 0, False), (2, 0, False), (2, 1, False)])
    assert report["unrefined"] == [[0, 2], [1]]
    assert "2 groups (view 00 + view 02; view 01)" in report["warnings"][0]
    assert np.allclose(poses[1], np.eye(4), atol=1e-6)
    assert [p["status"] for p in report["pairs"]][0] == "no overlap"


def test_one_view_keeps_its_pose():
    views, _ = _filtered(vs.on_turntable(vs.blob()), seed=13, views=2)
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    poses, report = register_views(views[:1], T[None], voxel=VOXEL)
    assert np.allclose(poses[0], T)


def test_colored_polish_agrees_with_the_geometry():
    """Coloured ICP runs where both views carry colour, and the result is as good as without it."""
    mesh = vs.on_turntable(vs.torus())
    views, scans = _filtered(mesh, seed=14)
    assert views[0]["colors"] is not None
    priors = np.stack([np.eye(4)] * len(views))
    plain, _ = register_views(views, priors, voxel=VOXEL)
    poses, report = register_views(views, priors, voxel=VOXEL, colored=True)
    assert sum(p["method"].endswith("colored ICP") for p in report["pairs"]) >= 8
    with_colour = _surface_error_in_gauge(views, poses, mesh, scans)
    without = _surface_error_in_gauge(views, plain, mesh, scans)
    assert max(with_colour) < 0.04
    assert np.mean(with_colour) < np.mean(without) + 0.005


def test_errors_of_five_degrees_still_register():
    mesh = vs.on_turntable(vs.torus())
    views, scans = _filtered(mesh, seed=21, angle_error_deg=5.0)
    assert np.degrees(np.abs([s["angle_error"] for s in scans])).max() > 4.5
    poses, report = register_views(views, np.stack([np.eye(4)] * len(views)), voxel=VOXEL)
    assert sum(p["status"] == "accepted" for p in report["pairs"]) >= 12
    assert max(_surface_error_in_gauge(views, poses, mesh, scans)) < 0.03
