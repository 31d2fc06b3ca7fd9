"""``rig mesh``: a job's simulated views to mesh.ply / mesh.json, clouds from elsewhere, bad input."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from geometry.mesh_io import read_mesh, write_ply
from geometry.open3d_cloud import write_cloud
from geometry.topology import mesh_topology
from rig.cli import main
from tests.geometry import virtual_scan as vs

SMALL = dict(width=200, height=200, f=400.0)


@pytest.fixture(scope="module")
def torus_job(tmp_path_factory):
    V, F = vs.on_turntable(vs.torus())
    views, _ = vs.scan(V, F, views=8, rng=np.random.default_rng(7), elevations_deg=(35.0, -35.0), **SMALL)
    job = vs.write_job(tmp_path_factory.mktemp("jobs") / "torus", views)
    return job, views, (V, F)


def _run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def meshed(torus_job):
    """``rig mesh JOB --json`` run once: (job, exit code, stdout, stderr)."""
    import contextlib
    import io

    job, _, _ = torus_job
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["mesh", str(job), "--target-vertices", "3000", "--json"])
    return job, code, out.getvalue(), err.getvalue()


def test_mesh_job_writes_mesh_and_report(torus_job, meshed):
    job, code, out, err = meshed
    _, views, truth = torus_job
    V, F = vs.in_gauge(truth, views)
    assert code == 0, err
    summary = json.loads(out)
    Vm, Fm = read_mesh(job / "mesh.ply")
    on_disk = json.loads((job / "mesh.json").read_text())
    topo = mesh_topology(Vm, Fm)
    for key in ("vertices", "faces", "boundaries", "euler", "genus"):
        assert on_disk["topology"][key] == topo[key] == summary["topology"][key]
    assert topo["genus"] == 1 and topo["boundaries"] == 0
    assert abs(topo["vertices"] / 3000 - 1) < 0.1
    assert on_disk["quality"]["share_all_angles_25"] >= 0.99
    assert len(on_disk["registration"]["pairs"]) == 16
    assert {"filter", "register", "reconstruct", "remesh", "total"} <= set(on_disk["timings_s"])
    d = vs.distances_to(V, F, Vm)
    assert d.mean() < 0.1
    # the views are left as they were; no temporary files remain
    assert sorted(p.name for p in job.iterdir()) == ["mesh.json", "mesh.ply", "views"]


def test_merged_mesh_runs_through_foliate(meshed, capsys, tmp_path):
    job, code, _, _ = meshed
    assert code == 0
    code, out, err = _run(["foliate", str(job / "mesh.ply"), "--out", str(tmp_path / "fol"), "--json"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["topology"]["genus"] == 1


def test_human_summary(meshed, capsys):
    from rig.commands.mesh import print_summary

    job, _, out, _ = meshed
    print_summary(dict(json.loads(out), mesh=str(job / "mesh.ply")))
    text = capsys.readouterr().out
    assert "genus 1" in text and "registration: 16/16 pairs accepted" in text and "mesh.ply" in text


def test_clouds_with_poses(torus_job, capsys, tmp_path):
    """Clouds from elsewhere, each in its own frame, with a poses file that brings them together."""
    _, views, truth = torus_job
    V, F = vs.in_gauge(truth, views)
    rng = np.random.default_rng(3)
    paths, poses = [], []
    for k, view in enumerate(views):
        # a made-up sensor frame per cloud: cloud = R (turntable points) + t, so pose = inverse
        R = vs.rot_z(rng.uniform(-np.pi, np.pi))
        t = rng.uniform(-50, 50, 3)
        path = tmp_path / f"scan_{k}.ply"
        write_cloud(path, view["points"] @ R.T + t, view["normals"] @ R.T, view["colors"])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R.T, -R.T @ t
        poses.append({"transform": T.tolist(), "camera": (R @ view["camera"] + t).tolist()})
        paths.append(str(path))
    (tmp_path / "poses.json").write_text(json.dumps(poses))
    out_mesh = tmp_path / "out" / "merged.ply"
    code, out, err = _run(["mesh", "--clouds", *paths, "--out", str(out_mesh), "--poses",
                           str(tmp_path / "poses.json"), "--target-vertices", "2000", "--json"], capsys)
    assert code == 0, err
    Vm, Fm = read_mesh(out_mesh)
    assert (out_mesh.with_suffix(".json")).is_file()
    assert vs.distances_to(V, F, Vm).mean() < 0.1
    assert mesh_topology(Vm, Fm)["genus"] == 1


# --- bad input: clear errors, exit code 3, nothing written ----------------------------------

def test_job_without_views(tmp_path, capsys):
    code, out, err = _run(["mesh", str(tmp_path)], capsys)
    assert code == 3
    assert "no views to merge" in err and "Traceback" not in err
    assert not (tmp_path / "mesh.ply").exists()


def test_empty_cloud_names_the_view_and_keeps_the_job(torus_job, tmp_path, capsys):
    job, _, _ = torus_job
    copy = tmp_path / "job"
    shutil.copytree(job / "views", copy / "views")
    (copy / "mesh.ply").write_text("an earlier mesh")
    write_ply(copy / "views" / "03" / "cloud.ply", np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    before = sorted(p.relative_to(copy) for p in copy.rglob("*"))
    code, out, err = _run(["mesh", str(copy)], capsys)
    assert code == 3
    assert "03" in err and "holds no points" in err
    assert sorted(p.relative_to(copy) for p in copy.rglob("*")) == before
    assert (copy / "mesh.ply").read_text() == "an earlier mesh"


def test_views_that_do_not_overlap_name_the_pair(torus_job, tmp_path, capsys):
    job, views, _ = torus_job
    # two views, the second pushed 300 mm away: nothing in common
    far = dict(views[1], points=views[1]["points"] + [300.0, 0, 0], camera=views[1]["camera"] + [300.0, 0, 0])
    vs.write_job(tmp_path / "job", [views[0], far])
    code, out, err = _run(["mesh", str(tmp_path / "job")], capsys)
    assert code == 3
    assert "do not overlap" in err and "view 01 and view 00" in err
    assert not (tmp_path / "job" / "mesh.ply").exists()


def test_unreadable_pose_json(torus_job, tmp_path, capsys):
    job, _, _ = torus_job
    copy = tmp_path / "job"
    shutil.copytree(job / "views", copy / "views")
    (copy / "views" / "02" / "pose.json").write_text("{not json")
    code, out, err = _run(["mesh", str(copy)], capsys)
    assert code == 3 and "pose.json" in err and "not valid JSON" in err


def test_option_errors(tmp_path, capsys):
    assert _run(["mesh"], capsys)[0] == 3
    code, _, err = _run(["mesh", "--clouds", str(tmp_path / "a.ply")], capsys)
    assert code == 3 and "--out" in err
    code, _, err = _run(["mesh", "--clouds", str(tmp_path / "missing.ply"), "--out", str(tmp_path / "m.ply")],
                        capsys)
    assert code == 3 and "not found" in err
    code, _, err = _run(["mesh", str(tmp_path), "--target-vertices", "10"], capsys)
    assert code == 3 and "too few" in err
    with pytest.raises(SystemExit):  # argparse: both sizes at once is a usage error
        main(["mesh", str(tmp_path), "--edge", "1", "--target-vertices", "1000"])


# --- the project's own structured-light simulator ---------------------------------------------

def test_scan_of_the_simulated_ring_merges_closed_with_its_genus(tmp_path, capsys):
    """rig scan's files as they come (phase-shifting simulator, turntable errors of 2 degrees rms,
    every view its own), merged with --closed: genus 1, on the surface where the views saw it."""
    from geometry.open3d_cloud import nearest_distances, read_cloud
    from rig.scanning import scan_job
    from sim.samples import sample_object

    job = tmp_path / "ring"
    scan_job(job, "sample:ring", views=8, sim=True, rng=np.random.default_rng(1), camera_scale=0.35,
             turntable_error_deg=2.0, save_maps=False)
    code, out, err = _run(["mesh", str(job), "--closed", "--target-vertices", "3000", "--json"], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["topology"]["genus"] == 1 and summary["topology"]["boundaries"] == 0
    assert summary["quality"]["share_all_angles_25"] >= 0.99
    V, F = sample_object("ring")
    Vm, Fm = read_mesh(job / "mesh.ply")
    P = np.concatenate([read_cloud(p)["points"] for p in sorted(job.glob("views/*/cloud.ply"))])
    S = vs.surface_samples(Vm, Fm)
    S = S[nearest_distances(S, P) < 1.0]  # the part the views saw (--closed invents the rest)
    # no data fixes the overall turn about the turntable axis (every view's angle is off): compare
    # after the best such turn, searched on a 0.1 degree grid
    turns = np.radians(np.arange(-2.0, 2.01, 0.1))
    d = min((vs.distances_to(V @ vs.rot_z(a).T, F, S) for a in turns), key=np.mean)
    assert d.mean() <= 0.1 and np.percentile(d, 95) <= 0.3, (d.mean(), np.percentile(d, 95))


def test_clouds_in_different_frames_without_poses_name_the_files(torus_job, tmp_path, capsys):
    _, views, _ = torus_job
    a, b = tmp_path / "a.ply", tmp_path / "b.ply"
    write_cloud(a, views[0]["points"], views[0]["normals"])
    write_cloud(b, views[1]["points"] @ vs.rot_z(1.5).T + [0, 0, 40.0], views[1]["normals"] @ vs.rot_z(1.5).T)
    code, out, err = _run(["mesh", "--clouds", str(a), str(b), "--out", str(tmp_path / "m.ply")], capsys)
    assert code == 3 and "do not overlap" in err
    assert "b.ply" in err and "a.ply" in err and "give poses" in err
    assert not (tmp_path / "m.ply").exists()


def _store_job_with_views(torus_job, root):
    """A job of a jobs store whose calibrate and scan stages are recorded, with the fixture's views."""
    from rig.config import load_config
    from rig.jobstore import JobStore
    from rig.station import job_params, stage_params

    src, _, _ = torus_job
    obj = root / "object.ply"
    obj.write_text("ply\n")
    store = JobStore(root / "jobs")
    params = job_params(load_config(sim=True), object_path=obj, sim=True, cut=False)
    job = store.create("ring", params=params)
    shutil.copytree(src / "views", job.dir / "views")
    (job.dir / "calibration.json").write_text("{}")
    (job.dir / "scan.json").write_text("{}")
    for stage, artifacts in (("calibrate", ["calibration.json"]), ("scan", ["views", "scan.json"])):
        job.stage_started(stage, stage_params(params, stage))
        job.stage_finished(stage, artifacts=artifacts)
    store.close()
    return job.dir


def test_a_store_job_is_meshed_through_its_record(torus_job, tmp_path, capsys):
    from geometry.errors import InputError
    from rig.jobstore import JobStore
    from rig.state_machine import State

    folder = _store_job_with_views(torus_job, tmp_path)
    code, out, err = _run(["mesh", str(folder), "--target-vertices", "3000", "--json"], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["mesh"] == str(folder / "mesh.ply") and (folder / "mesh.ply").is_file()
    assert "rig resume ring" in err
    with JobStore(tmp_path / "jobs", create=False) as store:
        job = store.job("ring")
        assert job.state is State.IDLE
        assert job.params["target_vertices"] == 3000
        ok, why = job.stage_complete("mesh", {"target_vertices": 3000, "closed": None})
        assert ok, why     # the mesh on disk is the recorded one: resume will not mesh again
        assert "stopped after mesh" in job.history()[-1]["reason"]
    assert not list(folder.glob(".stage-*"))
    # a job's mesh is sized by its vertex count: --edge is for folders and clouds
    code, _, err = _run(["mesh", str(folder), "--edge", "2"], capsys)
    assert code == InputError.exit_code and "--target-vertices" in err


# --- views without a turntable: each in its own camera frame, merged by registration alone ------

def _camera_views(views, elevations, seed):
    """Views of the lumpy mesh seen from known cameras, each expressed in its camera's own frame
    (as ``rig scan`` writes them without a turntable), with the object-to-camera transforms."""
    V, F = vs.lumpy()
    scans, _ = vs.scan(V, F, views=views, rng=np.random.default_rng(seed), elevations_deg=elevations,
                       angle_error_deg=0.0, target=(0.0, 0.0, 0.0), **SMALL)
    frames = [vs.camera_frame(s["camera"], (0.0, 0.0, 0.0)) for s in scans]
    return [vs.moved_view(s, G) for s, G in zip(scans, frames)], frames, (V, F)


@pytest.fixture(scope="module")
def camera_views():
    return _camera_views(5, (30.0, -10.0), seed=7)


@pytest.mark.slow  # registration of 10 pairs, Poisson and remeshing: 20 to 35 s on the shared VM
def test_camera_frame_views_merge_by_registration_alone(camera_views, tmp_path, capsys):
    views, frames, (V, F) = camera_views
    assert np.allclose(views[0]["camera"], 0.0)  # the contract: the camera centre is the origin
    job = vs.write_camera_job(tmp_path / "job", views)
    code, out, err = _run(["mesh", str(job), "--target-vertices", "3000", "--json"], capsys)
    assert code == 0, err
    summary = json.loads(out)
    registration = summary["registration"]
    assert registration["method"] == "free" and "view 00" in summary["frame"]
    accepted = [p for p in registration["pairs"] if p["status"] == "accepted"]
    assert len(accepted) >= 4
    for p in registration["pairs"]:
        assert {"scales", "starts", "chosen"} <= set(p["coarse"])
        if p["status"] == "accepted":
            assert {"scale", "candidate", "inliers", "fitness", "rmse_mm"} <= set(p["coarse"]["chosen"])
        assert {"matches", "hypotheses", "candidates", "voxel_mm"} <= set(p["coarse"]["scales"][0])
    # the mesh lies on the true surface as view 00's camera saw it
    Vm, Fm = read_mesh(job / "mesh.ply")
    G = frames[0]
    d = vs.distances_to(V @ G[:3, :3].T + G[:3, 3], F, Vm)
    assert d.mean() < 0.1 and np.percentile(d, 95) < 0.3, (d.mean(), np.percentile(d, 95))
    assert json.loads((job / "mesh.json").read_text())["registration"]["method"] == "free"
    from rig.commands.mesh import print_summary
    print_summary(dict(summary, mesh=str(job / "mesh.ply")))
    text = capsys.readouterr().out
    assert "registration without a turntable" in text and "camera frame of view 00" in text


def test_a_single_camera_view_meshes_alone_and_open(camera_views, tmp_path, capsys):
    views, frames, (V, F) = camera_views
    job = vs.write_camera_job(tmp_path / "job", views[:1])
    code, out, err = _run(["mesh", str(job), "--target-vertices", "2000", "--json"], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["registration"]["method"] == "none" and summary["registration"]["pairs"] == []
    # one side seen: an open surface (closing it would invent the far side)
    assert summary["topology"]["boundaries"] >= 1 and not summary["closed"]
    Vm, Fm = read_mesh(job / "mesh.ply")
    G = frames[0]
    d = vs.distances_to(V @ G[:3, :3].T + G[:3, 3], F, Vm)
    assert d.mean() < 0.1, d.mean()


def test_camera_frame_views_that_do_not_overlap_are_refused(tmp_path, capsys):
    views, _, _ = _camera_views(2, (0.0,), seed=8)  # opposite sides: nothing in common
    job = vs.write_camera_job(tmp_path / "job", views)
    code, out, err = _run(["mesh", str(job)], capsys)
    assert code == 3 and "Traceback" not in err
    assert "without a turntable" in err and "view 01 cannot be joined to view 00" in err
    assert not (job / "mesh.ply").exists()


def test_a_camera_frame_pose_that_contradicts_itself(camera_views, tmp_path, capsys):
    views, _, _ = camera_views
    job = vs.write_camera_job(tmp_path / "job", views[:2])
    pose_path = job / "views" / "01" / "pose.json"
    pose = json.loads(pose_path.read_text())
    pose["R_obj_from_cam"] = vs.rot_z(0.5).tolist()
    pose_path.write_text(json.dumps(pose))
    code, out, err = _run(["mesh", str(job)], capsys)
    assert code == 3 and "R_obj_from_cam" in err and "pose.json" in err and "Traceback" not in err
    pose["R_obj_from_cam"] = np.eye(3).tolist()
    pose["T_turntable_from_cloud"] = np.eye(4).tolist()
    pose_path.write_text(json.dumps(pose))
    code, out, err = _run(["mesh", str(job)], capsys)
    assert code == 3 and "T_turntable_from_cloud" in err


def test_clouds_with_camera_frame_poses_take_the_free_registration(tmp_path, capsys):
    views, _, _ = _camera_views(2, (0.0,), seed=8)  # opposite sides: refused, which shows the path taken
    paths = []
    for k, view in enumerate(views):
        paths.append(str(tmp_path / f"cam_{k}.ply"))
        write_cloud(paths[-1], view["points"], view["normals"])
    (tmp_path / "poses.json").write_text(json.dumps([{"frame": "camera", "camera": [0, 0, 0]}] * 2))
    code, out, err = _run(["mesh", "--clouds", *paths, "--out", str(tmp_path / "m.ply"), "--poses",
                           str(tmp_path / "poses.json")], capsys)
    assert code == 3 and "without a turntable" in err and "cam_1.ply cannot be joined to" in err
    assert not (tmp_path / "m.ply").exists()


# --- views on a calibrated turntable's poses: merged on them where they overlap too little --------

@pytest.fixture(scope="module")
def calibrations(tmp_path_factory):
    """The simulated rig calibrated once, as a job's calibrate stage does it (small camera), and
    the same calibration without its turntable axis: a rig that does not know its turntable."""
    from rig.config import load_config
    from rig.device_set import DeviceSet

    folder = tmp_path_factory.mktemp("calibration")
    bench = DeviceSet(load_config(sim=True), simulated=True).calibration_bench()
    bench.calibrate(folder / "calibration.json", rng=np.random.default_rng([0, 0]), camera_scale=0.35)
    calibration = json.loads((folder / "calibration.json").read_text())
    assert calibration["turntable_axis_dir_cam"] is not None
    calibration.update(turntable_axis_point_cam=None, turntable_axis_dir_cam=None)
    (folder / "no_axis.json").write_text(json.dumps(calibration))
    return folder / "calibration.json", folder / "no_axis.json"


def _scan(job, obj, views, calibration, **options):
    from rig.scanning import scan_job

    scan_job(job, obj, views=views, calibration=calibration, sim=True, rng=np.random.default_rng(1),
             save_maps=False, **options)
    return job


def _seen_distances(job, V, F):
    """The merged mesh against the true surface where the views saw it: the distance (mm) of the
    mesh's samples to the truth, and the share of the truth's seen samples within 0.5 mm of the
    mesh (what was seen is there)."""
    from geometry.open3d_cloud import nearest_distances, read_cloud

    Vm, Fm = read_mesh(job / "mesh.ply")
    P = np.concatenate([read_cloud(p)["points"] for p in sorted(job.glob("views/*/cloud.ply"))])
    S = vs.surface_samples(Vm, Fm)
    d = vs.distances_to(V, F, S[nearest_distances(S, P) < 1.0])  # a closed mesh invents the rest
    T = vs.surface_samples(V, F)
    back = vs.distances_to(Vm, Fm, T[nearest_distances(T, P) < 1.0])
    return d, float(np.mean(back < 0.5))


@pytest.mark.slow  # a scan and a merge per case: 5 to 25 s each on the shared VM
@pytest.mark.parametrize("sample", ["ring", "vase"])
@pytest.mark.parametrize("views", [2, 3, 4, 6])
def test_turntable_views_merge_on_their_calibrated_poses(calibrations, sample, views, tmp_path, capsys,
                                                           caplog):
    """Views a calibrated turntable placed: registered where they overlap (4 and 6 views of these
    objects overlap by 17% and more), merged on the turntable's poses with a warning giving the
    overlap where they overlap too little for ICP (2 and 3 views: 0% to 9%); on the true surface
    either way."""
    from sim.samples import sample_object

    job = _scan(tmp_path / "job", f"sample:{sample}", views, calibrations[0])
    code, out, err = _run(["mesh", str(job), "--target-vertices", "3000", "--json"], capsys)
    assert code == 0, err
    on_disk = json.loads((job / "mesh.json").read_text())
    assert on_disk["registration"]["method"] == "turntable"
    if views <= 3:
        [warning] = on_disk["warnings"]
        assert "turntable" in warning and "unrefined" in warning and "overlap" in warning, warning
        # the overlap it gives is the pairs' own, as mesh.json lists them
        overlaps = sorted(round(100 * p["overlap"]) for p in on_disk["registration"]["pairs"])
        assert f"overlap {overlaps[0]}%" in warning
        # the views left on their poses fall into groups (a pair that overlaps enough is refined
        # within its group): together the groups hold every view once, and there are two or more
        groups = on_disk["registration"]["unrefined"]
        assert sorted(i for g in groups for i in g) == list(range(views)) and len(groups) >= 2, groups
        if all(len(g) == 1 for g in groups):
            assert "every view is merged on its turntable pose" in warning, warning
        else:
            assert f"fall into {len(groups)} groups" in warning, warning
        assert [r.getMessage() for r in caplog.records if r.levelname == "WARNING"] == [warning]  # the log
    else:
        assert on_disk["warnings"] == [] and on_disk["registration"]["unrefined"] is None
        assert all(p["status"] == "accepted" for p in on_disk["registration"]["pairs"] if not p["loop_closure"])
    V, F = sample_object(sample)
    d, covered = _seen_distances(job, V, F)
    assert d.mean() <= 0.1 and np.percentile(d, 95) <= 0.25, (d.mean(), np.percentile(d, 95))
    assert covered >= 0.95, covered


@pytest.mark.slow
@pytest.mark.parametrize("views", [2, 3])
def test_views_that_overlap_too_little_are_refused_without_the_turntable(calibrations, views, tmp_path, capsys):
    """The Kitten (no symmetry a shape could slide along), 2 and 3 views: on the calibrated
    turntable they are merged on its poses, on the true surface; from a rig that does not know its
    turntable (registration by shape alone) and from poses that do not say they are a calibrated
    turntable's, the same views are refused, and nothing is written."""
    kitten = "/work/shared/data/meshes/kitten.ply"
    job = _scan(tmp_path / "turntable", kitten, views, calibrations[0], fit_mm=150.0)
    code, out, err = _run(["mesh", str(job), "--target-vertices", "3000", "--json"], capsys)
    assert code == 0, err
    [warning] = json.loads(out)["warnings"]  # every view on its pose, or groups of views on theirs
    assert "merged on" in warning and "turntable" in warning and "overlap" in warning, warning
    V, F = read_mesh(kitten)
    d, covered = _seen_distances(job, V * json.loads((job / "scan.json").read_text())["object_scale"], F)
    # a wider bound than the samples': the Kitten's ears and tail are finer than a 3000-vertex mesh,
    # the more so as the mesh closes what 3 views did not see (the Kitten has a handle, which the
    # conformal stage maps only closed): its 3000 vertices spread over 28% more surface, and the
    # 95th percentile went from under 0.4 to 0.401 (Poisson's closed surface: 0.404)
    assert d.mean() <= 0.15 and np.percentile(d, 95) <= 0.45 and covered >= 0.95, \
        (d.mean(), np.percentile(d, 95), covered)
    # the same clouds with poses that are not known to be a calibrated turntable's
    plain = tmp_path / "plain"
    shutil.copytree(job / "views", plain / "views")
    for path in plain.glob("views/*/pose.json"):
        pose = json.loads(path.read_text())
        del pose["turntable"], pose["frame"]
        path.write_text(json.dumps(pose))
    code, out, err = _run(["mesh", str(plain)], capsys)
    assert code == 3 and "do not overlap enough to register" in err and "Traceback" not in err
    assert not (plain / "mesh.ply").exists()
    # a rig without a turntable axis: camera frames, registration alone
    job = _scan(tmp_path / "free", kitten, views, calibrations[1], fit_mm=150.0)
    assert json.loads((job / "scan.json").read_text())["frame"] == "camera"
    code, out, err = _run(["mesh", str(job)], capsys)
    assert code == 3 and "without a turntable" in err and "cannot be joined to view 00" in err
    assert "Traceback" not in err and not (job / "mesh.ply").exists()


@pytest.mark.slow  # a scan (small camera) and a merge at the station's resolution: 30 to 45 s
@pytest.mark.parametrize("views", [6, 8])
def test_scanned_ring_by_default_is_the_true_ring_everywhere(calibrations, views, tmp_path, capsys):
    """The ring as a station job meshes it (the mode by default, the station's mesh resolution; 6
    turntable views as the demo scans it, 8 as the station does): no view sees the underside of
    its lower half, and the surface closing it must still be the ring's, or the conformal map
    gets another torus. Judged against the simulator's truth everywhere the mesh exists, by the
    share of the truth it covers, and by the lattice of the true ring's torus (tau = i sqrt(R^2 -
    r^2) / r = 2.040i; the map of the true mesh gives 2.041i).
    Measured here (camera 0.35): 6 views within 2.9 mm of the truth everywhere (mean 0.31),
    88% of the truth within 1 mm, tau 1.992i (2.4% off); 8 views 1.8 mm, 0.18, 96%, 2.018i
    (1.1%). Before (Poisson's own guess of the unseen underside), 6 views: 9.7 mm, 0.95, 77%,
    1.861i (8.8%); at the full camera the mode by default left the underside open and the
    conformal stage closed it with a fan: tau 1.04i (49%)."""
    from rig.config import load_config
    from geometry.conformal import conformal_map
    from sim.samples import sample_object

    job = _scan(tmp_path / "job", "sample:ring", views, calibrations[0])
    target = load_config(sim=True).job["target_vertices"]
    code, out, err = _run(["mesh", str(job), "--target-vertices", str(target), "--json"], capsys)
    assert code == 0, err
    Vm, Fm = read_mesh(job / "mesh.ply")
    topo = mesh_topology(Vm, Fm)
    assert topo["genus"] == 1 and topo["boundaries"] == 0 and topo["components"] == 1, topo
    V, F = sample_object("ring")
    d = vs.distances_to(V, F, vs.surface_samples(Vm, Fm, rng=np.random.default_rng(0)))
    assert d.max() <= 4.0 and d.mean() <= 0.5, (d.max(), d.mean())
    back = vs.distances_to(Vm, Fm, vs.surface_samples(V, F, rng=np.random.default_rng(1)))
    assert np.mean(back < 1.0) >= 0.85 and back.max() <= 4.0, (np.mean(back < 1.0), back.max())
    tau = complex(*conformal_map(Vm, Fm).info["tau"])
    truth = 1j * np.sqrt(50.0 ** 2 - 22.0 ** 2) / 22.0
    assert abs(tau - truth) / abs(truth) <= 0.04, tau
