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

import dataclasses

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


# -- rigs of every layout: the depth from the axis that carries it, filters that judge depth ------

from sim.rigs import LAYOUTS, chessboard_albedo  # noqa: E402

#: Short and long range: (distance, baseline, camera field, projector field, board, square), mm.
RANGES = {500: (500.0, 150.0, 275.0, 400.0, (220.0, 170.0), 25.0),
          3600: (3600.0, 620.0, 800.0, 1500.0, (700.0, 520.0), 100.0)}


def _predicted_flatness(rig, truth, pixels, plane, sigma_col, sigma_row):
    """The flatness RMS (mm off the plane) that the decoded coordinates' spreads stand for, from the
    simulator's truth and the true rig alone: how fast each projector coordinate moves along the
    camera ray at the true point (central differences of the projection), the two combined by
    their inverse variances, seen along the board's normal."""
    P = truth.points_cam[pixels[:, 0], pixels[:, 1]]
    d = P / np.linalg.norm(P, axis=1, keepdims=True)
    step = 1e-3 * np.linalg.norm(P, axis=1, keepdims=True)
    duv = (rig.projector.project(rig.cam_to_proj(P + step * d)) -
           rig.projector.project(rig.cam_to_proj(P - step * d))) / (2 * step)
    info = (duv[:, 0] / sigma_col) ** 2
    if sigma_row is not None:
        info = info + (duv[:, 1] / sigma_row) ** 2
    return float(np.sqrt(np.mean((d @ plane[:3]) ** 2 / info)))


def _layout_rig(distance, layout, camera_size=(320, 256), camera_fov=None):
    dist, baseline, cam_fov, proj_fov, board, square = RANGES[distance]
    rig = rig_at(dist, baseline, camera_size=camera_size, camera_fov_mm=camera_fov or cam_fov,
                 projector_fov_mm=proj_fov, direction=LAYOUTS[layout])
    return rig, board, square


def _noisy_maps(truth, rng, *, sigma_col, rows=None, valid=None):
    """Maps from the truth: columns with Gaussian noise of ``sigma_col`` px (and that spread
    predicted), rows whole-pixel (``rows="whole"``, OpenCV's Gray code) or none."""
    valid = truth.lit if valid is None else valid
    h, w = valid.shape
    ones = np.ones((h, w), np.float32)
    sigma_col = np.broadcast_to(np.asarray(sigma_col, np.float32), (h, w))
    column = truth.proj_uv[..., 0] + sigma_col * rng.standard_normal((h, w))
    row = np.round(truth.proj_uv[..., 1]) if rows == "whole" else None
    return PhaseMaps(column=np.where(valid, column, np.nan), row=None if row is None else np.where(valid, row, np.nan),
                     valid=valid, mean=100 * ones, modulation=ones, quality=ones,
                     coord_std=np.where(valid, sigma_col, np.inf).astype(np.float32), masks={}, wrapped={},
                     level_modulation={}, noise_sigma=1.0, phase_noise=0.01, noise_model=(1.0, 0.0),
                     stats={"column_quantum": 0.0, **({"row_quantum": 1.0} if rows == "whole" else {})})


@pytest.mark.parametrize("distance", [500, 3600])
@pytest.mark.parametrize("layout", ["beside", "above", "diagonal"])
def test_depth_comes_from_the_axis_that_carries_it(layout, distance):
    """Sub-pixel columns (0.1 px) and whole-pixel rows, as OpenCV's Gray code with a sub-pixel column
    decode gives: with the projector above the camera the row carries the depth (at 3.6 m one column
    is hundreds of mm of depth, one row about 16), and a solve from the column alone is tens of mm
    off flat. Both coordinates, weighted by their spreads and the depth each carries, are flat to
    what those spreads predict, on every layout; scan.json's figures say which axis it was."""
    rig, _, _ = _layout_rig(distance, layout)
    V, F, plane = flat_board(rig, distance, 0.6 * distance, 0.5 * distance, tilt_deg=20)
    truth = StructuredLightSim(V, F, rig, SimOptics()).truth(0.0)
    maps = _noisy_maps(truth, np.random.default_rng(3), sigma_col=0.1, rows="whole")
    cloud = triangulate(maps, rig)
    assert cloud.stats["points"] >= 0.95 * maps.valid.sum()
    predicted = _predicted_flatness(rig, truth, cloud.pixels, plane, 0.1, 1 / np.sqrt(12))
    assert _flatness(cloud.points, plane) <= 1.2 * predicted
    depth = cloud.stats["depth"]
    assert depth["carried_by"] == {"beside": "column", "above": "row", "diagonal": "both"}[layout]
    # one projector pixel's depth, against the rule of thumb z^2 / (f_p b) for each axis
    b = rig.projector_center_cam
    f_p = rig.projector.K[0, 0]
    for axis, component in (("column", b[0]), ("row", b[1])):
        rule = distance ** 2 / (f_p * abs(component))
        assert 0.6 * rule < depth["mm_per_px"][axis] < 1.6 * rule, (axis, depth)


def test_steps_test_judges_both_neighbours():
    """A sub-pixel point (0.03 px) next to a whole-pixel one (0.29 px, as where a crossing failed)
    agrees with it within their joint spread and is kept; next to a wrong one (2.5 px off) the
    less certain one goes, not both. Today's test took each pixel's tolerance from its own spread:
    the good point was refused and the wide one judged by its own wide band."""
    distance = 3600
    rig = rig_at(distance, 200, camera_size=(320, 256), camera_fov_mm=200, projector_fov_mm=1500)
    V, F, plane = flat_board(rig, distance, 300, 250, tilt_deg=20)
    truth = StructuredLightSim(V, F, rig, SimOptics()).truth(0.0)
    h, w = truth.lit.shape
    rr, cc = np.mgrid[0:h, 0:w]
    coarse = (rr % 5 == 2) & (cc % 5 == 2) & truth.lit  # isolated: 4% of the pixels
    wrong = coarse & ((rr // 5 + cc // 5) % 2 == 0)
    sigma = np.where(coarse, np.float32(1 / np.sqrt(12)), np.float32(0.03))
    maps = _noisy_maps(truth, np.random.default_rng(5), sigma_col=sigma)
    column = np.where(coarse, np.round(truth.proj_uv[..., 0]), maps.column)
    column = np.where(wrong, truth.proj_uv[..., 0] + 2.5, column)
    maps = dataclasses.replace(maps, column=np.where(maps.valid, column, np.nan))
    _, P = triangulate(maps, rig, return_map=True)
    kept = np.isfinite(P[..., 2])
    fine = truth.lit & ~coarse
    interior = np.zeros_like(fine)
    interior[3:-3, 3:-3] = fine[3:-3, 3:-3]
    assert kept[interior].mean() > 0.995
    assert kept[coarse & ~wrong].mean() > 0.95
    assert not kept[wrong].any()


def test_border_rule_spares_colour_edges():
    """A chessboard whose black squares did not decode: the white squares' borders are colour
    edges, flat across, and keep their points (today a band round every white square went)."""
    distance = 500
    rig, _, _ = _layout_rig(distance, "beside")
    V, F, plane = flat_board(rig, distance, 0.6 * distance, 0.5 * distance, tilt_deg=20)
    albedo = chessboard_albedo(rig, distance, 20.0, tilt_deg=20)
    truth = StructuredLightSim(V, F, rig, SimOptics(), albedo=albedo).truth(0.0)
    white = truth.lit & (truth.albedo > 0.5)
    assert 0.3 < white.sum() / truth.lit.sum() < 0.7
    maps = _noisy_maps(truth, np.random.default_rng(6), sigma_col=0.03, valid=white)
    cloud = triangulate(maps, rig)
    assert cloud.stats["points"] > 0.99 * white.sum()
    assert _flatness(cloud.points, plane) < 0.2


def test_points_without_immediate_neighbours_keep_their_normal():
    """Where every other column failed to decode, a point has no neighbour left or right: its normal
    comes from its 5 x 5 window, and it is kept (today it had none and was dropped)."""
    distance = 500
    rig, _, _ = _layout_rig(distance, "beside")
    V, F, plane = flat_board(rig, distance, 0.6 * distance, 0.5 * distance, tilt_deg=20)
    truth = StructuredLightSim(V, F, rig, SimOptics()).truth(0.0)
    h, w = truth.lit.shape
    cc = np.arange(w)[None, :].repeat(h, 0)
    sparse = truth.lit & ~((cc % 2 == 1) & (cc > w // 3) & (cc < 2 * w // 3))
    maps = _noisy_maps(truth, np.random.default_rng(8), sigma_col=0.03, valid=sparse)
    cloud = triangulate(maps, rig)
    assert cloud.stats["points"] > 0.99 * sparse.sum()
    n_true = truth.normals_cam[cloud.pixels[:, 0], cloud.pixels[:, 1]]
    assert np.percentile(np.einsum("ij,ij->i", cloud.normals, n_true), 1) > 0.99


#: Where the acceptance below fails for the decode's part of issue 24, not the triangulation's.
_DECODE_SHORTFALLS = {
    ("graycode", "diagonal", 500): "1.23x the predicted flatness (0.045 against 0.036 mm): the camera rows' "
                                   "crossings span 0.8 to 1.2 projector px per camera px, which lock to the middle "
                                   "between samples differently, and one histogram unlocks them; where a camera pixel "
                                   "spans 0.8 to 1 projector px they err by 0.039 camera px RMS against 0.027 "
                                   "predicted (0.034 against 0.027 over all rows' crossings)",
}


def _acceptance_case(sequence, layout, distance):
    marks = []
    if (sequence, layout, distance) in _DECODE_SHORTFALLS:
        marks = [pytest.mark.xfail(strict=True, raises=AssertionError,
                                   reason=_DECODE_SHORTFALLS[(sequence, layout, distance)])]
    return pytest.param(sequence, layout, distance, marks=marks, id=f"{sequence}-{layout}-{distance}")


@pytest.mark.parametrize("sequence, layout, distance", [
    _acceptance_case(seq, layout, distance) for seq in ("graycode", "phase-rows")
    for layout in ("above", "diagonal") for distance in (500, 3600)])
def test_chessboard_of_any_layout_is_kept_and_flat_to_the_predicted_noise(sequence, layout, distance):
    """Issue 24's acceptance on the simulator: a printed chessboard (black squares 8%, white 85%) tilted
    20 degrees, the projector above or diagonal to the camera at 0.5 and 3.6 m, a real rig's noise
    and defocus, OpenCV's Gray code with rows or phase shifting both ways. At least 95% of the
    decoded board pixels become points, and the board is flat to within 1.2 times what the decoded
    coordinates' own predicted spreads stand for (propagated through the true rig, not taken from
    the triangulation's report). Measured before this issue's triangulation: 63% to 93% kept with
    Gray code and 76% to 89% with phase shifting, and up to 56 times the predicted flatness with the
    projector above (phase shifting at 3.6 m: 38.8 mm against 0.69; Gray code 12.9 against 2.2)."""
    from rig.phase_decode import decode_phase
    from rig.scanning import _Sequence

    rig, (width, height), square = _layout_rig(distance, layout, camera_size=(640, 512))
    V, F, plane = flat_board(rig, distance, width, height, tilt_deg=20)
    optics = real_rig_optics(focus_mm=distance, aperture_px=3)
    sim = StructuredLightSim(V, F, rig, optics, albedo=chessboard_albedo(rig, distance, square, tilt_deg=20))
    truth = sim.truth(0.0)
    rng = np.random.default_rng(1)
    if sequence == "graycode":
        maps = graycode_maps(sim.render_sequence(graycode_patterns(rig.projector.size), 0.0, rng=rng),
                             rig.projector.size)
    else:
        seq = _Sequence("phase", rig.projector.size, rows=True, gamma=optics.projector_gamma)
        maps = decode_phase(sim.render_sequence(seq.images, 0.0, rng=rng), seq.phase)
    decoded = maps.valid & truth.hit
    assert decoded.sum() > 0.4 * truth.lit.sum()  # the white squares at least
    cloud = triangulate(maps, rig)
    on_board = truth.hit[cloud.pixels[:, 0], cloud.pixels[:, 1]]
    assert on_board.sum() >= 0.95 * decoded.sum()
    px = cloud.pixels[on_board]
    sigma_col = maps.coord_std[px[:, 0], px[:, 1]].astype(float)
    if maps.row_std is not None:
        sigma_row = maps.row_std[px[:, 0], px[:, 1]].astype(float)
    elif maps.stats.get("row_quantum"):
        sigma_row = np.full(len(px), 1 / np.sqrt(12))  # whole-pixel rows: a uniform quantum's spread
    else:
        sigma_row = sigma_col  # a phase decode that predicts its columns only: rows alike
    predicted = _predicted_flatness(rig, truth, px, plane, sigma_col, sigma_row)
    assert _flatness(cloud.points[on_board], plane) <= 1.2 * predicted


@pytest.fixture(scope="module")
def issue_rig_board():
    """The issue's recording as the simulator makes it: the projector about 620 mm above the camera
    and 80 mm beside it, a chessboard 3.6 m away (one column about 78 mm of depth, one row about 9),
    OpenCV's Gray code with rows, a real rig's noise and defocus."""
    distance = 3600.0
    rig = rig_at(distance, 625, camera_size=(640, 512), camera_fov_mm=800, projector_fov_mm=1500,
                 direction=(80, -620))
    V, F, plane = flat_board(rig, distance, 700, 520, tilt_deg=20)
    sim = StructuredLightSim(V, F, rig, real_rig_optics(focus_mm=distance, aperture_px=3),
                             albedo=chessboard_albedo(rig, distance, 100, tilt_deg=20))
    images = sim.render_sequence(graycode_patterns(rig.projector.size), 0.0, rng=np.random.default_rng(2))
    theirs = _opencv_points(graycode_maps(images, rig.projector.size, subpixel=False), rig)
    ours = triangulate(graycode_maps(images, rig.projector.size), rig)
    return ours, theirs, plane


def test_the_issues_rig_keeps_what_opencv_keeps(issue_rig_board):
    """At least 90% of the points a plain OpenCV decode and cv2.triangulatePoints make (measured:
    107%, 109,471 against 102,211; 72% before issue 24), and flatter (0.21 against 2.24 mm; 1.86 with
    sub-pixel rows locked to the middle between samples, 2.51 before)."""
    ours, theirs, plane = issue_rig_board
    assert ours.stats["points"] >= 0.9 * len(theirs)
    assert _flatness(ours.points, plane) < _flatness(theirs, plane)
    assert ours.stats["depth"]["carried_by"] in ("row", "both")


def test_the_issues_rig_is_twice_as_flat_as_opencv(issue_rig_board):
    """Sub-pixel rows (unlocked crossings) carry the depth: at most half OpenCV's flatness RMS."""
    ours, theirs, plane = issue_rig_board
    assert _flatness(ours.points, plane) <= 0.5 * _flatness(theirs, plane)
