"""The job parameters' declarations (rig.stages.param): each declared once; every bad value refused
when the job is made, by `rig run` (exit 2) and by the web API (400), before any job folder exists;
`rig run`'s options and docs/WEB.md's list are the declarations'; good values still make the job
they made before the declarations (its recorded parameters, value for value and in order)."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from starlette.testclient import TestClient

from rig.cli import build_parser, main
from rig.config import load_config
from rig.jobstore import JobStore
from rig.stages import PARAMS, STAGES, WEB_PARAMS, ParamError, param
from rig.stages.param import markdown_table
from rig.station import DEFAULTS, check_params, job_params, stage_params
from rig.web.app import create_app
from rig.web.console import Console

ROOT = Path(__file__).resolve().parents[2]

#: Bad values as the web sends them (JSON), written here by hand: out of range, of the wrong type,
#: not one of the choices. Every parameter the web takes must have some (checked below).
BAD_JSON = {
    "cut": ["yes", 1],
    "sim_time_scale": [0, -1, "fast", 1e9],
    "seed": [-1, 1.5, "x"],
    "calibration": [5],
    "sim_calibration": ["maybe", True],
    "camera_scale": [0, 2.0, "half"],
    "views": [0, 361, 2.5, True],
    "scan_options": [5, {"bogus": 1}, {"steps": 2}, {"patterns": "fringes"}],
    "sequence": ["fringes", 3],
    "steps": [2, 65, "four"],
    "cycles": [3, 1, 512],
    "gamma": [0, -1, "manual", 11],
    "target_vertices": [99, 10 ** 7, "many"],
    "closed": ["yes", 1],
    "strips": [0, -3, 2.5, "12"],
    "strips_v": [0, 1001],
    "width_mm": [0, -2, "wide"],
    "size_mm": [0, -150, False],
    "min_width_mm": [-1, "3"],
    "even_widths": [0.5, -1, "even"],
    "sheet": ["big", "0x400", 600],
    "margin": [-1, "5"],
    "spacing": [-0.5],
    "material": ["", 3],
    "paper": ["a3"],
    "nest": ["best"],
    "nest_seconds": [0, -60, 7200],
    "check": ["no"],
    "sheet_preset": ["nope", 3],
    "material_preset": ["gold"],
}

#: Bad values of `rig run`'s options, as typed.
BAD_FLAGS = {
    "--sim-time-scale": ["0", "fast"], "--seed": ["-1", "1.5"], "--camera-scale": ["0", "2"],
    "--views": ["0", "361", "abc"], "--sequence": ["fringes"], "--steps": ["2", "65"], "--cycles": ["3", "512"],
    "--gamma": ["0", "manual"], "--target-vertices": ["99"], "--strips": ["0", "-3", "2.5"],
    "--strips-v": ["1001"], "--width": ["0", "-2"], "--size": ["0", "nan"], "--min-width": ["-1", "inf"],
    "--even-widths": ["0.5", "-1"], "--paper": ["a3"], "--nest": ["best"], "--nest-seconds": ["0", "7200"],
    "--sheet": ["nope"], "--material": ["gold"],
}


@pytest.fixture(scope="module")
def mesh(tmp_path_factory):
    from rig.commands.demo import sample_mesh

    return sample_mesh("ring", tmp_path_factory.mktemp("object"))


def _client(root: Path) -> tuple[TestClient, JobStore]:
    store = JobStore(root)
    console = Console(load_config(None, sim=True), store, sim=True)
    # not entered: no lifespan, no emulators; a job that is made would spawn a worker (none is)
    return TestClient(create_app(console, token=None, local=True), base_url="http://127.0.0.1:8000"), store


def _job_folders(root: Path) -> list[str]:
    return [p.name for p in root.iterdir() if p.is_dir() and p.name != "samples"] if root.exists() else []


# --- the declarations --------------------------------------------------------------------------
def test_each_parameter_is_declared_once_and_every_stage_names_declarations():
    names = [n for p in PARAMS for n in p.names]
    assert len(names) == len(set(names))
    for s in STAGES:
        for p in s.params:
            assert param(p.name) is p, f"{s.name} declares its own {p.name}"
    # the two stages that depend on the seed share one declaration
    calibrate, scan = (s for s in STAGES if s.name in ("calibrate", "scan"))
    assert {p.name for p in calibrate.params} & {p.name for p in scan.params} == {
        "sim", "seed", "sim_calibration", "camera_scale"}
    assert set(DEFAULTS) == {p.name for p in PARAMS if p.stored and p.within is None
                             and p.name not in ("object", "object_sha256")}


def test_every_default_passes_its_own_declaration():
    for p in PARAMS:
        if p.settable and p.default is not None:
            assert p.validate(p.default) == p.default, p.name
    # the station configuration's defaults too (they override the declarations')
    job = load_config(None).job
    for p in PARAMS:
        if p.config and p.stored:
            p.validate(job[p.config])


def test_the_bad_values_cover_every_parameter_the_web_takes():
    assert set(BAD_JSON) == {p.name for p in WEB_PARAMS}
    flags = {f for p in PARAMS for f in ([p.flag] if p.flag else [])}
    assert set(BAD_FLAGS) == flags - {"--port", "--patterns"}  # a port is any URL; --patterns is --sequence


@pytest.mark.parametrize("name, value", [(n, v) for n, vs in BAD_JSON.items() for v in vs])
def test_job_params_refuses_every_bad_value(mesh, name, value):
    with pytest.raises(ParamError) as exc:
        job_params(load_config(None, sim=True), object_path=mesh, sim=True, **{name: value})
    text = str(exc.value)
    assert exc.value.exit_code == 2
    shown = name if name != "scan_options" or not isinstance(value, dict) else None
    assert shown is None or shown in text, text
    if shown and not isinstance(value, dict):
        assert repr(value) in text and "must be" in text, text


# --- the console -------------------------------------------------------------------------------
@pytest.mark.parametrize("flag, text", [(f, t) for f, ts in BAD_FLAGS.items() for t in ts])
def test_rig_run_refuses_every_bad_option_with_exit_2_and_no_job(tmp_path, capsys, mesh, flag, text):
    jobs = tmp_path / "jobs"
    try:
        code = main(["run", "--object", str(mesh), "--sim", "--jobs", str(jobs), f"{flag}={text}"])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and text in err and (flag in err or param_of(flag).name in err), err
    assert not jobs.exists()


def param_of(flag: str):
    return next(p for p in PARAMS if p.flag == flag)


def test_rig_run_min_width_minus_one_exits_2_within_seconds(tmp_path, mesh):
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "rig.cli", "run", "--object", str(mesh), "--sim",
                           "--jobs", str(tmp_path / "jobs"), "--min-width", "-1"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    seconds = time.perf_counter() - start
    assert proc.returncode == 2, proc.stderr
    assert "--min-width" in proc.stderr and "-1" in proc.stderr and "at least 0" in proc.stderr
    assert not (tmp_path / "jobs").exists()
    assert seconds < 30, seconds  # an import of the station and a parse: no stage ran


def test_rig_run_options_are_the_declarations():
    parser = build_parser()
    run = next(a for a in parser._subparsers._group_actions[0].choices.items() if a[0] == "run")[1]
    group = next(g for g in run._action_groups if g.title == "job")
    options = {s for a in group._group_actions for s in a.option_strings} - {"--name"}
    declared = {f for p in PARAMS for f in ([p.flag, *p.flag_aliases] if p.flag else [s[0] for s in p.switches])}
    assert options == declared
    for a in group._group_actions:
        if a.dest != "name":
            assert param(a.dest).name == a.dest   # the option's dest is the job parameter's name


def test_rig_foliate_min_width_is_the_declaration(tmp_path, capsys):
    from rig.stages.foliate import MIN_WIDTH_MM

    foliate = build_parser()._subparsers._group_actions[0].choices["foliate"]
    action = next(a for a in foliate._actions if "--min-width" in a.option_strings)
    assert action.default == MIN_WIDTH_MM.default == 3.0   # the paper's 3 mm, written once
    with pytest.raises(SystemExit) as exc:
        main(["foliate", str(tmp_path / "m.ply"), "--out", str(tmp_path / "o"), "--min-width", "-1"])
    assert exc.value.code == 2 and "--min-width: must be a number of at least 0" in capsys.readouterr().err


# --- the web -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name, value", [(n, v) for n, vs in BAD_JSON.items() for v in vs])
def test_the_web_answers_400_naming_the_parameter(tmp_path, name, value):
    client, store = _client(tmp_path / "jobs")
    r = client.post("/api/jobs", json={"object": "sample:ring", "params": {name: value}})
    assert r.status_code == 400, r.text
    body = r.json()
    assert body["kind"] == "ParamError"
    if not isinstance(value, dict):
        assert name in body["error"] and repr(value) in body["error"], body
    assert store.jobs() == [] and _job_folders(store.root) == []


def test_the_web_refuses_the_stations_own_and_unknown_names(tmp_path):
    client, store = _client(tmp_path / "jobs")
    for params in ({"port": "socket://x:1"}, {"io": "x:2"}, {"min_width": 3}, {"object": "x.ply"}):
        r = client.post("/api/jobs", json={"object": "sample:ring", "params": params})
        assert r.status_code == 400 and next(iter(params)) in r.json()["error"], r.text
    assert store.jobs() == []


# --- docs/WEB.md -------------------------------------------------------------------------------
def test_docs_web_lists_the_declarations():
    text = (ROOT / "docs" / "WEB.md").read_text()
    listed = text.split("<!-- job parameters: begin -->\n", 1)[1].split("<!-- job parameters: end -->", 1)[0]
    assert listed == markdown_table(WEB_PARAMS), (
        "docs/WEB.md's job parameters differ from the declarations: paste "
        "rig.stages.param.markdown_table(rig.stages.WEB_PARAMS) between its markers")
    names = re.findall(r"^\| `(\w+)`", listed, flags=re.M)
    assert names == [p.name for p in WEB_PARAMS]
    for p in PARAMS:
        if not p.web:
            assert f"`{p.name}`" in text.split("### Job parameters", 1)[0]  # said to be refused


# --- good values -------------------------------------------------------------------------------
def test_names_aliases_and_scan_options_map_onto_the_declarations(mesh):
    config = load_config(None, sim=True)
    flat = job_params(config, object_path=mesh, sim=True, sequence="slmaster", steps=12, cycles=16, gamma=2.2)
    alias = job_params(config, object_path=mesh, sim=True, patterns="slmaster",
                       scan_options={"steps": 12, "cycles": 16, "gamma": 2.2})
    old = job_params(config, object_path=mesh, sim=True,
                     scan_options={"patterns": "slmaster", "steps": 12, "cycles": 16, "gamma": 2.2})
    want = {"patterns": "slmaster", "steps": 12, "cycles": 16, "gamma": 2.2}  # scan_job's keywords
    assert flat["scan_options"] == alias["scan_options"] == old["scan_options"] == want
    assert stage_params(flat, "scan")["scan_options"] == want
    assert "sequence" not in flat and "patterns" not in flat
    # a default given is no option: the scan of a job that names it is the scan of one that does not
    same = job_params(config, object_path=mesh, sim=True, sequence="phase", cycles=32, gamma="auto")
    assert same["scan_options"] == {}
    assert check_params({"min_width_mm": 0, "even_widths": 0})["min_width_mm"] == 0.0
    with pytest.raises(ParamError, match="given twice"):
        check_params({"sequence": "phase", "patterns": "slmaster"})


def test_a_job_with_no_parameters_records_what_it_recorded_before_the_declarations(mesh):
    """The parameters of a plain job, value for value and in order, as job_params made them before
    the declarations (main at 51489b1): the job record, and so every stage's record, is the same."""
    before = {"cut": True, "sim_time_scale": 50.0, "sim": True, "seed": 0, "calibration": None,
              "sim_calibration": "calibrate", "camera_scale": 1.0, "views": 8, "scan_options": {},
              "target_vertices": 8000, "closed": None, "strips": 12, "strips_v": 12, "width_mm": None,
              "size_mm": 150.0, "min_width_mm": 3.0, "even_widths": 3.0, "sheet": "600x400", "margin": 5.0,
              "spacing": 3.0, "material": "card", "paper": None, "nest": "fast", "nest_seconds": 60.0,
              "port": None, "io": None, "check": False}
    got = job_params(load_config(None, sim=True), object_path=mesh, sim=True)
    assert json.dumps({k: got[k] for k in got if not k.startswith("object")}) == json.dumps(before)
    assert list(got)[-2:] == ["object", "object_sha256"]
