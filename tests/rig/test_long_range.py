"""The scanner where real data broke it, on the simulator made as real: other distances and baselines,
a calibration slightly off, whole-pixel Gray code at 3.6 m, a real rig's noise and defocus.

A real 1280 x 1024 camera and 1024 x 768 projector scanning a board 3.6 m away made no points at all
with the triangulation tuned on the desktop simulator: the column solve (Newton in depth from a start
fitted at 280 to 650 mm) failed where the projector's distortion is strong, a fixed 2 px row check
refused a calibration off by a tenth of a degree, and a neighbour test of fixed pixel footprints
refused the 10 mm treads of whole-pixel Gray code. Each case below is one of those, and each fails
on that code (measured when this file was written): 233,466 of 1,310,720 pixels unsolved at 3.6 m
with the strong distortion; every point refused by the row check with the 0.1 degree error; with
the row check out of the way, 67% of the whole-pixel board kept (82,220 refused as outliers), and
87.5% of the points left when 2% of the pixels fail to decode, against the 96.5% asked here.
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from rig.camera_model import PinholeModel, RigGeometry
from rig.graycode import graycode_patterns
from rig.phase_decode import PhaseMaps
from rig.scanning import graycode_maps
from rig.triangulate import REJECTION_CODES, intersect_columns, triangulate
from sim.rigs import flat_board, rig_at
from sim.structured_light_sim import SimOptics, StructuredLightSim, real_rig_optics

#: A real calibration's distortion (SLMaster's plaque rig): a large k3 on both lenses.
CAMERA_DIST = np.array([-0.071, -0.185, 2.3e-4, 5.5e-4, 1.84])
PROJECTOR_DIST = np.array([-0.042, -0.66, -6.9e-4, 1.06e-3, 3.46])


def _strongly_distorted(rig):
    return RigGeometry(PinholeModel(rig.camera.K, CAMERA_DIST, rig.camera.size),
                       PinholeModel(rig.projector.K, PROJECTOR_DIST, rig.projector.size),
                       rig.R_proj_from_cam, rig.t_proj_from_cam, rig.turntable_axis_point_cam, rig.turntable_axis_dir_cam)


def _exact_maps(truth, *, rows=False):
    h, w = truth.lit.shape
    ones = np.ones((h, w), np.float32)
    return PhaseMaps(column=np.where(truth.lit, truth.proj_uv[..., 0], np.nan),
                     row=np.where(truth.lit, truth.proj_uv[..., 1], np.nan) if rows else None, valid=truth.lit,
                     mean=100 * ones, modulation=ones, quality=ones, coord_std=0 * ones, masks={}, wrapped={},
                     level_modulation={}, noise_sigma=1.0, phase_noise=0.01, noise_model=(1.0, 0.0))


@pytest.mark.parametrize("distance, baseline", [(100, 40), (400, 180), (1500, 120), (3600, 450), (6000, 600),
                                                (3600, 1500)])
def test_column_solve_converges_at_any_distance_and_baseline(distance, baseline):
    rig = _strongly_distorted(rig_at(distance, baseline, camera_size=(320, 256), camera_fov_mm=0.3 * distance,
                                     projector_fov_mm=0.42 * distance))
    V, F, _ = flat_board(rig, distance, 0.6 * distance, 0.5 * distance)
    truth = StructuredLightSim(V, F, rig, SimOptics()).truth(0.0)
    rows, cols = np.nonzero(truth.lit)
    assert len(rows) > 0.95 * truth.lit.size
    rays = rig.camera.pixel_rays[rows, cols]
    s, row_at = intersect_columns(rig, rays, truth.proj_uv[rows, cols, 0])
    assert np.isfinite(s).all()
    assert np.max(np.abs(rays * s[:, None] - truth.points_cam[rows, cols])) < 1e-6 * distance
    assert np.max(np.abs(row_at - truth.proj_uv[rows, cols, 1])) < 1e-6
    # the float32 path of the scanner: every pixel solved, points within a micrometre per metre
    cloud, P = triangulate(_exact_maps(truth), rig, return_map=True)
    assert cloud.stats["rejected"]["no_solution"] == 0
    good = np.isfinite(P[..., 2])
    assert np.max(np.linalg.norm(P[good] - truth.points_cam[good], axis=1)) < 1e-5 * distance + 2e-3


@pytest.fixture(scope="module")
def board_at_3600():
    """Whole-pixel Gray code of a tilted board at 3.6 m, with a real rig's noise and defocus, and a
    calibration 0.1 degree off about the camera's x axis (what a calibration made at another
    distance carries)."""
    distance = 3600.0
    rig = rig_at(distance, 450, camera_size=(640, 512), camera_fov_mm=800, projector_fov_mm=1500)
    V, F, plane = flat_board(rig, distance, 1100, 900, tilt_deg=20)
    sim = StructuredLightSim(V, F, rig, real_rig_optics(focus_mm=3400, aperture_px=3))
    images = sim.render_sequence(graycode_patterns(rig.projector.size), 0.0, rng=np.random.default_rng(0))
    tilt, _ = cv2.Rodrigues(np.radians(0.1) * np.array([1.0, 0.0, 0.0]))
    calibration = RigGeometry(rig.camera, rig.projector, tilt @ rig.R_proj_from_cam, rig.t_proj_from_cam,
                              rig.turntable_axis_point_cam, rig.turntable_axis_dir_cam)
    return rig, calibration, images, plane, sim.truth(0.0)


def _flatness(points, plane):
    """RMS distance to the true plane, after its mean offset (what a calibration error adds)."""
    d = points @ plane[:3] - plane[3]
    return float(np.sqrt(np.mean((d - d.mean()) ** 2)))


def _opencv_points(maps, rig):
    """What a plain OpenCV pipeline makes: every decoded pixel, whole-pixel column and row,
    cv2.triangulatePoints on undistorted points."""
    rr, cc = np.nonzero(maps.valid)
    cam = cv2.undistortPoints(np.stack([cc, rr], 1).astype(np.float64)[:, None], rig.camera.K,
                              rig.camera.dist).reshape(-1, 2)
    proj = cv2.undistortPoints(np.stack([maps.column[maps.valid], maps.row[maps.valid]], 1).astype(np.float64)[:, None],
                               rig.projector.K, rig.projector.dist).reshape(-1, 2)
    X = cv2.triangulatePoints(np.hstack([np.eye(3), np.zeros((3, 1))]),
                              np.hstack([rig.R_proj_from_cam, rig.t_proj_from_cam[:, None]]), cam.T, proj.T)
    return (X[:3] / X[3]).T


def test_whole_pixel_gray_code_keeps_its_staircase(board_at_3600):
    rig, calibration, images, plane, truth = board_at_3600
    maps = graycode_maps(images, rig.projector.size, subpixel=False)
    assert maps.valid.sum() > 0.85 * truth.lit.sum()
    cloud = triangulate(maps, calibration)
    rejected = cloud.stats["rejected"]
    # the row check follows the calibration's drift instead of refusing all of it
    assert rejected["row_disagrees"] < 0.01 * maps.valid.sum() and rejected["row_band_px"] < 3
    # the neighbour test keeps the treads: one column is about 10 mm of depth here
    assert cloud.stats["points"] > 0.95 * maps.valid.sum()
    # whole columns: a staircase of about 10 mm treads, 10 / sqrt(12) = 2.9 mm RMS
    assert 2.0 < _flatness(cloud.points, plane) < 3.5


def test_subpixel_columns_beat_whole_pixels_and_opencv(board_at_3600):
    rig, calibration, images, plane, truth = board_at_3600
    whole = graycode_maps(images, rig.projector.size, subpixel=False)
    sub = graycode_maps(images, rig.projector.size)
    assert sub.stats["subpixel_fraction"] > 0.7
    ours = triangulate(sub, calibration)
    theirs = _opencv_points(whole, calibration)
    # the board keeps at least 80% of what a plain OpenCV decode triangulates, and is flatter
    assert ours.stats["points"] >= 0.8 * len(theirs)
    flat_ours, flat_theirs = _flatness(ours.points, plane), _flatness(theirs, plane)
    assert flat_ours < 0.65 * flat_theirs
    assert flat_ours < 0.65 * _flatness(triangulate(whole, calibration).points, plane)


def test_single_failed_decodes_are_no_edges(board_at_3600):
    """One failed pixel in a decoded region (noise, a speck) is not a silhouette: its neighbours stay."""
    rig, calibration, images, plane, truth = board_at_3600
    maps = graycode_maps(images, rig.projector.size)
    rng = np.random.default_rng(7)
    rr, cc = np.nonzero(maps.valid)
    pick = rng.choice(len(rr), size=len(rr) // 50, replace=False)
    holes = maps.valid.copy()
    holes[rr[pick], cc[pick]] = False
    import dataclasses

    holed = dataclasses.replace(maps, valid=holes, column=np.where(holes, maps.column, np.nan),
                                row=np.where(holes, maps.row, np.nan))
    full = triangulate(maps, calibration)
    pierced = triangulate(holed, calibration)
    # 2% of the pixels removed costs about 2% of the points, not the 8% more of their neighbours
    assert pierced.stats["points"] > 0.965 * full.stats["points"]
    why = pierced.stats["rejected_map"]
    assert (why == REJECTION_CODES["outliers"]).sum() < 0.01 * holes.sum()
