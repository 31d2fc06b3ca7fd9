"""Registration without a turntable: FPFH + RANSAC, fine ICP and a pose graph, against known poses.

The truth is made here, not computed by the code under test: views of a mesh without symmetries
are ray-cast from known cameras, then each is moved into its own random frame (a turn of 30 to
120 degrees about a random axis and a shift of up to 50 mm), and the registration must find the
relative poses again.
"""
from __future__ import annotations

import numpy as np
import pytest

from geometry.cloud_filter import filter_view
from geometry.coarse_registration import coarse_align, coarse_voxel, describe, distinct_poses, kabsch
from geometry.errors import InputError
from geometry.registration import register_views_free, rotation_angle

from . import virtual_scan as vs

RAYS = dict(width=200, height=200, f=400.0)
VOXEL = 0.6


def _views_in_random_frames(*, views, elevations, seed):
    """Views of the lumpy mesh, each in its own random frame; also the frames (object -> view)."""
    rng = np.random.default_rng(seed)
    V, F = vs.lumpy()
    scans, _ = vs.scan(V, F, views=views, rng=rng, elevations_deg=elevations, angle_error_deg=0.0,
                       target=(0.0, 0.0, 0.0), **RAYS)
    frames = [vs.random_frame(rng) for _ in scans]
    moved = [vs.moved_view(s, G) for s, G in zip(scans, frames)]
    return [filter_view(m, voxel=VOXEL, camera=m["camera"]) for m in moved], frames


@pytest.fixture(scope="module")
def five_views():
    return _views_in_random_frames(views=5, elevations=(30.0, -10.0), seed=7)


def _pose_errors(view, pose, truth):
    """(rotation error in degrees, RMS displacement in mm over the view's points) of a pose."""
    E = np.linalg.inv(truth) @ pose
    P = view["points"]
    shift = np.sqrt(np.mean(np.sum((P @ E[:3, :3].T + E[:3, 3] - P) ** 2, axis=1)))
    return float(np.degrees(rotation_angle(E))), float(shift)


def test_kabsch_recovers_a_known_motion_in_batches():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(4, 10, 3)) * 20
    truth = np.stack([vs.random_frame(rng, degrees=(0.0, 180.0)) for _ in range(4)])
    B = A @ np.swapaxes(truth[:, :3, :3], 1, 2) + truth[:, None, :3, 3]
    assert np.allclose(kabsch(A, B), truth, atol=1e-9)
    # a mirror image is not a rotation: the best proper rotation is returned, determinant +1
    T = kabsch(A[0], A[0] * [1, 1, -1])
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def test_distinct_poses_drops_repeats():
    rng = np.random.default_rng(1)
    a, b = vs.random_frame(rng), vs.random_frame(rng)
    nudged = a @ vs.rigid(vs.rot_z(np.radians(2.0)), [0.5, 0.0, 0.0])
    assert distinct_poses(np.stack([a, nudged, b, a]), centre=np.zeros(3), shift=3.0) == [0, 2]


def test_coarse_align_finds_the_pose_and_is_the_same_every_run(five_views):
    views, frames = five_views
    s, t = 4, 0  # neighbours on the ring of cameras, about 40% overlap
    truth = frames[t] @ np.linalg.inv(frames[s])
    voxel = coarse_voxel(views[s]["points"])
    # a coarse voxel from the cloud's size: about 1,500 points of a 70 mm view
    assert 0.8 < voxel < 2.0
    a, b = describe(views[s], voxel=voxel), describe(views[t], voxel=voxel)
    T, report = coarse_align(a, b, seed=3)
    angle, shift = _pose_errors(views[s], T[0], truth)
    # RANSAC's best is a start for ICP: within a few degrees and a few voxels
    assert angle < 5.0 and shift < 3 * voxel, (angle, shift, report["candidates"])
    assert report["candidates"][0]["inliers"] >= 20 and report["matches"] > 100
    again, _ = coarse_align(a, b, seed=3)
    assert np.array_equal(T, again)


@pytest.mark.slow  # 10 pairs, each with up to 8 RANSAC starts: 8 to 19 s on the shared VM
def test_free_registration_recovers_the_relative_poses(five_views):
    views, frames = five_views
    poses, report = register_views_free(views, voxel=VOXEL)
    assert np.array_equal(poses[0], np.eye(4))
    for k in range(1, len(views)):
        truth = frames[0] @ np.linalg.inv(frames[k])  # view k's frame -> view 0's frame
        angle, shift = _pose_errors(views[k], poses[k], truth)
        # measured 0.06 to 0.13 degrees and 0.02 to 0.07 mm (the noise is 0.03 mm along the rays)
        assert angle < 0.5 and shift < 0.2, (k, angle, shift)
    accepted = [p for p in report["pairs"] if p["status"] == "accepted"]
    assert len(accepted) >= len(views) - 1
    assert sum(p["in_tree"] for p in report["pairs"]) == len(views) - 1
    for p in accepted:
        assert p["final_rmse_mm"] < p["on_surface_tolerance_mm"]
        assert p["coarse"]["starts"] >= 1 and len(p["coarse"]["scales"]) == 2
    # the pairs that were turned down were wrong: their pose disagrees with the truth
    for p in report["pairs"]:
        if p["status"] == "poor fit":
            assert p["rmse_mm"] > 2 * p["on_surface_tolerance_mm"]
    assert report["method"] == "free" and "view 00" in report["frame"]


def test_views_that_do_not_overlap_are_named():
    # two cameras on opposite sides of the object, at the same height: nothing seen by both
    views, _ = _views_in_random_frames(views=2, elevations=(0.0,), seed=8)
    with pytest.raises(InputError, match=r"view 01 cannot be joined to view 00; closest pairs: "
                                         r"view 01 and view 00 \(overlap \d+%"):
        register_views_free(views, voxel=VOXEL)


def test_one_view_is_its_own_frame():
    views, _ = _views_in_random_frames(views=2, elevations=(30.0,), seed=9)
    poses, report = register_views_free(views[:1], voxel=VOXEL)
    assert np.array_equal(poses, np.eye(4)[None])
    assert report["pairs"] == []


def test_the_same_views_register_the_same_way_every_run(five_views):
    views, frames = five_views
    pair = [views[0], views[4]]  # neighbours on the ring of cameras
    poses, report = register_views_free(pair, voxel=VOXEL)
    again, report_again = register_views_free(pair, voxel=VOXEL)
    assert np.array_equal(poses, again)
    assert report["pairs"] == report_again["pairs"]
    angle, shift = _pose_errors(views[4], poses[1], frames[0] @ np.linalg.inv(frames[4]))
    assert angle < 0.5 and shift < 0.2, (angle, shift)
