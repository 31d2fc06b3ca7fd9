"""Camera model, ray casting and triangulation against independent truths (OpenCV, analytic hits)."""
import json

import cv2
import numpy as np
import pytest

from geometry.errors import InputError
from geometry.raycast import RayScene, cast_rays
from rig.camera_model import PinholeModel, RigGeometry, default_rig


def _points_in_view(model, rng, n=500):
    px = rng.uniform([0, 0], [model.width - 1, model.height - 1], size=(n, 2))
    depth = rng.uniform(300, 500, size=n)
    return model.rays(px) * (depth / model.rays(px)[:, 2])[:, None], px


def test_project_matches_opencv_projectpoints():
    rng = np.random.default_rng(1)
    for model in (default_rig().camera, default_rig().projector):
        P, _ = _points_in_view(model, rng)
        ours = model.project(P)
        ref, _ = cv2.projectPoints(P.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), model.K, model.dist)
        assert np.max(np.abs(ours - ref.reshape(-1, 2))) < 1e-6


def test_rays_invert_projection_at_pixel_centres():
    rng = np.random.default_rng(2)
    model = default_rig().camera
    P, px = _points_in_view(model, rng)
    assert np.max(np.abs(model.project(P) - px)) < 1e-7
    d = model.rays(px)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    # pixel_rays: row i, column j is the ray of (u, v) = (j, i)
    small = model.scaled(0.1)
    assert small.pixel_rays.shape == (102, 128, 3)
    assert np.allclose(small.pixel_rays[7, 11], small.rays(np.array([[11.0, 7.0]]))[0])
    # scaling keeps pixel centres at integers: a point seen at (u, v) lands at ((u+0.5) f - 0.5, ...)
    P = np.array([[10.0, -20.0, 400.0]])
    u, v = model.project(P)[0]
    assert np.allclose(small.project(P)[0], [(u + 0.5) * 0.1 - 0.5, (v + 0.5) * 0.1 - 0.5])


def test_rig_json_roundtrip_and_bad_input():
    rig = default_rig()
    back = RigGeometry.from_json(json.dumps(rig.to_json()))
    assert np.allclose(back.camera.K, rig.camera.K) and np.allclose(back.R_proj_from_cam, rig.R_proj_from_cam)
    assert np.allclose(back.turntable_axis_point_cam, rig.turntable_axis_point_cam)
    bad = rig.to_json()
    del bad["projector"]
    with pytest.raises(InputError, match="projector"):
        RigGeometry.from_json(bad)
    with pytest.raises(InputError):
        PinholeModel(np.eye(3), np.zeros(3), (10, 10))


def test_turntable_frame_is_right_handed_about_the_axis():
    rig = default_rig()
    R0, t0 = rig.cam_from_turntable(0.0)
    R1, _ = rig.cam_from_turntable(np.pi / 2)
    assert np.allclose(R0 @ R0.T, np.eye(3)) and np.linalg.det(R0) > 0
    assert np.allclose(R0[:, 2], rig.turntable_axis_dir_cam)
    assert R0[2, 0] < 0  # x axis points back towards the camera at angle 0
    # a quarter turn maps the old x axis onto the old y axis
    assert np.allclose(R1[:, 0], R0[:, 1])
    assert np.allclose(t0, rig.turntable_axis_point_cam)


def test_raycast_hits_are_exact_in_double_precision():
    # two triangles of the plane z = 400.123456789, far from the origin
    z = 400.123456789
    V = np.array([[-100, -100, z], [100, -100, z], [100, 100, z], [-100, 100, z]], float)
    F = np.array([[0, 1, 2], [0, 2, 3]])
    rng = np.random.default_rng(3)
    d = np.column_stack([rng.uniform(-0.2, 0.2, (1000, 2)), np.ones(1000)])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t, fid, bary = cast_rays(V, F, np.zeros((1, 3)), d)
    assert np.all(fid >= 0)
    assert np.max(np.abs(t * d[:, 2] - z)) < 1e-9
    P = t[:, None] * d
    A, B, C = V[F[fid, 0]], V[F[fid, 1]], V[F[fid, 2]]
    Q = (1 - bary.sum(1))[:, None] * A + bary[:, :1] * B + bary[:, 1:] * C
    assert np.max(np.abs(P - Q)) < 1e-9
    # misses
    t, fid, bary = RayScene(V, F).cast(np.zeros((2, 3)), np.array([[0, 0, -1.0], [1.0, 0, 0]]))
    assert np.all(np.isinf(t)) and np.all(fid == -1) and np.all(np.isnan(bary))


def test_shadow_rays():
    V = np.array([[-1, -1, 5], [1, -1, 5], [0, 1, 5]], float)
    scene = RayScene(V, np.array([[0, 1, 2]]))
    o = np.zeros((2, 3))
    d = np.array([[0, 0, 1.0], [0, 0, 1.0]])
    assert scene.occluded(o, d, np.array([10.0, 4.0])).tolist() == [True, False]


# -- triangulation on exact projector coordinates ------------------------------------------------

from rig.phase_decode import PhaseMaps  # noqa: E402
from rig.triangulate import REJECTION_CODES, intersect_columns, triangulate  # noqa: E402


@pytest.fixture(scope="module")
def exact_view():
    from sim.samples import sample_object
    from sim.structured_light_sim import SimOptics, StructuredLightSim

    rig = default_rig().scaled(0.3)
    V, F = sample_object("vase")
    return rig, StructuredLightSim(V, F, rig, SimOptics()).truth(0.7)


def _maps(truth, rows=True, column=None, row=None):
    valid = truth.lit.copy()
    h, w = valid.shape
    col = np.where(valid, truth.proj_uv[..., 0] if column is None else column, np.nan)
    rw = np.where(valid, truth.proj_uv[..., 1] if row is None else row, np.nan) if rows else None
    ones = np.ones((h, w), np.float32)
    return PhaseMaps(column=col, row=rw, valid=valid, mean=100 * ones, modulation=ones, quality=ones,
                     coord_std=ones, masks={}, wrapped={}, level_modulation={}, noise_sigma=1.0, phase_noise=0.01,
                     noise_model=(1.0, 0.0))


@pytest.mark.parametrize("method", ["plane", "ray"])
def test_exact_coordinates_give_exact_points(exact_view, method):
    rig, truth = exact_view
    cloud, P = triangulate(_maps(truth), rig, method=method, return_map=True)
    good = np.isfinite(P[..., 2])
    assert good.sum() > 0.97 * truth.lit.sum()
    err = np.linalg.norm(P[good] - truth.points_cam[good], axis=1)
    assert np.max(err) < 2e-3  # float32 rays and Newton's stopping rule stay far below the noise
    assert np.median(np.einsum("ij,ij->i", cloud.normals, truth.normals_cam[good])) > 0.995
    assert cloud.colors.shape == (len(cloud), 3) and np.all((cloud.colors >= 0) & (cloud.colors <= 1))
    assert np.array_equal(cloud.points, P[cloud.pixels[:, 0], cloud.pixels[:, 1]])


def test_float64_intersection_agrees(exact_view):
    rig, truth = exact_view
    rows, cols = np.nonzero(truth.lit)
    rays = rig.camera.pixel_rays[rows, cols]
    s, row_at = intersect_columns(rig, rays, truth.proj_uv[rows, cols, 0])
    assert np.max(np.abs(rays * s[:, None] - truth.points_cam[rows, cols])) < 1e-6
    assert np.max(np.abs(row_at - truth.proj_uv[rows, cols, 1])) < 1e-6


def test_outliers_and_row_disagreement_are_rejected(exact_view):
    rig, truth = exact_view
    rows, cols = np.nonzero(truth.lit)
    column = truth.proj_uv[..., 0].copy()
    row = truth.proj_uv[..., 1].copy()
    k = len(rows) // 2
    r, c = rows[k], cols[k]
    column[r, c] += 15.0  # one flying pixel, tens of mm off its neighbours
    row[rows[k + 40], cols[k + 40]] += 9.0  # a decoded row that disagrees with the column
    cloud, P = triangulate(_maps(truth, column=column, row=row), rig, return_map=True)
    assert np.isnan(P[r, c, 2]) and np.isnan(P[rows[k + 40], cols[k + 40], 2])
    why = cloud.stats["rejected_map"]
    assert why[rows[k + 40], cols[k + 40]] == REJECTION_CODES["row_disagrees"]
    assert why[r, c] in (REJECTION_CODES["row_disagrees"], REJECTION_CODES["outliers"])
    # exact rows: the band is the 1 px floor, and only the two tampered pixels fall outside it
    assert cloud.stats["rejected"]["row_disagrees"] in (1, 2) and cloud.stats["rejected"]["row_band_px"] == 1.0
    # without rows nothing but its neighbours tells the flying pixel: the steps test does
    far = column.copy()
    far[r, c] += 25.0  # 40 columns: about 19 mm here, twice the neighbours' tolerance
    columns_only, P1 = triangulate(_maps(truth, column=far, rows=False), rig, return_map=True)
    assert np.isnan(P1[r, c, 2]) and columns_only.stats["rejected_map"][r, c] == REJECTION_CODES["outliers"]
    kept, _ = triangulate(_maps(truth, column=column, rows=False), rig, min_neighbours=0, return_map=True)
    assert len(kept) > len(columns_only)


def test_triangulation_bad_input(exact_view):
    rig, truth = exact_view
    with pytest.raises(InputError, match="calibration"):
        triangulate(_maps(truth), None)
    with pytest.raises(InputError, match="calibrated camera"):
        triangulate(_maps(truth), default_rig())
    with pytest.raises(InputError, match="needs decoded rows"):
        triangulate(_maps(truth, rows=False), rig, method="ray")


# -- the real plaque (../shared): what the filters that judge depth keep ------------------------

from tests.shared_data import PLAQUE, needs_plaque  # noqa: E402


def _patch_rms(P, t=7):
    """Plane-fit RMS of every whole t x t patch (all points present) of an organised map (h, w, 3)."""
    h, w, _ = P.shape
    H, W = h // t * t, w // t * t
    Q = P[:H, :W].reshape(H // t, t, W // t, t, 3).transpose(0, 2, 1, 3, 4).reshape(-1, t * t, 3)
    Q = Q[np.isfinite(Q[..., 2]).all(axis=1)]
    X = Q - Q.mean(axis=1, keepdims=True)
    return np.sqrt(np.maximum(np.linalg.eigvalsh(np.einsum("nki,nkj->nij", X, X))[:, 0], 0) / (t * t))


@needs_plaque
def test_plaque_keeps_more_points_and_no_less_flat():
    """SLMaster's real plaque: the triangulation before issue 24 made 213,751 points of 216,275
    decoded, with 4,201 whole 7 x 7 patches at 0.2838 mm median plane-fit RMS; the depth-judging
    filters keep at least as many points (216,195 measured: no band round the decoded region's
    holes) and the patches are no rougher."""
    from rig.recording import read_recording, recording_files
    from rig.slmaster import SinusCompleGrayCode, decode_slmaster, read_slmaster_calibration

    rig = RigGeometry.from_json(read_slmaster_calibration(PLAQUE / "caliInfo.yml", (1920, 1024)))
    maps = decode_slmaster(read_recording(recording_files(PLAQUE / "images")), SinusCompleGrayCode())
    cloud, P = triangulate(maps, rig, return_map=True)
    assert cloud.stats["points"] >= 213_751
    patches = _patch_rms(P)
    assert len(patches) >= 4201 and np.median(patches) <= 0.2838 + 5e-4
    assert cloud.stats["depth"]["carried_by"] == "column"
