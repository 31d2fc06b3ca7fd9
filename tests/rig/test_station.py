"""The coordinator's bookkeeping, with stand-in stages that count their calls.

The real stages run in test_demo.py and test_station_crash.py; here the stand-ins let every path
of the coordinator (skip, re-run on changed parameters or changed artifacts, fault, reset, abort)
be checked in milliseconds.
"""
from __future__ import annotations

import dataclasses

import pytest

from geometry.errors import InputError, JobStateError
from rig.config import load_config
from rig.jobstore import JobStore
from rig.stages import STAGES
from rig.state_machine import State
from rig.station import Station, job_params


class CountingStation(Station):
    """The registry's stages with stand-in work: each writes one small artifact (through the real
    staging) and counts its calls."""

    def __init__(self, *a, fail=None, **k):
        super().__init__(*a, stages=[dataclasses.replace(s, run=self._stand_in(s.name)) for s in STAGES], **k)
        self.calls = []
        self.fail = fail

    def _stand_in(self, stage):
        return lambda ctx: getattr(self, f"_fake_{stage}")(ctx)

    def replace_run(self, stage, run):
        self.stages[stage] = dataclasses.replace(self.stages[stage], run=run)

    def _fake(self, ctx, stage, name):
        self.calls.append(stage)
        if self.fail == stage:
            raise InputError(f"{stage} broke on purpose")
        with ctx.staging() as (tmp, promoted):
            if stage == "scan":
                assert (tmp / "calibration.json").read_text().startswith("calibrate")  # inputs linked in
            (tmp / name).write_text(f"{stage} {ctx.params.get('strips')} {len(self.calls)}")
        return {"timings_s": {"total": 0.0}}, promoted

    def _fake_calibrate(self, ctx):
        return self._fake(ctx, "calibrate", "calibration.json")

    def _fake_scan(self, ctx):
        return self._fake(ctx, "scan", "scan.json")

    def _fake_mesh(self, ctx):
        return self._fake(ctx, "mesh", "mesh.ply")

    def _fake_foliate(self, ctx):
        self.calls.append("foliate")
        with ctx.staging() as (tmp, promoted):
            (tmp / "foliate").mkdir()
            (tmp / "foliate" / "strips.json").write_text(str(ctx.params["strips"]))
        return {}, promoted

    def _fake_layout(self, ctx):
        return self._fake(ctx, "layout", "sheets")

    def _fake_cut(self, ctx):
        self.calls.append("cut")
        (ctx.dir / "cut.json").write_text("{}")
        return {}, ["cut.json"]


@pytest.fixture
def station(tmp_path):
    obj = tmp_path / "object.ply"
    obj.write_text("ply\n")
    config = load_config(sim=True)
    store = JobStore(tmp_path / "jobs")
    params = job_params(config, object_path=obj, sim=True, cut=False)
    return CountingStation(config, store), params


def test_full_run_then_nothing_redone(station):
    st, params = station
    job = st.new_job(params, "j")
    results = st.run(job)
    assert st.calls == ["calibrate", "scan", "mesh", "foliate", "layout"]
    assert [r.status for r in results] == ["ran"] * 5
    assert job.state is State.READY_TO_CUT
    assert [h["to"] for h in job.history()] == ["calibrating", "scanning", "meshing", "foliating",
                                                "laying_out", "ready_to_cut"]
    assert (job.dir / "foliate" / "strips.json").read_text() == "12"
    assert not list(job.dir.glob(".stage-*"))
    st.calls.clear()
    results = st.run(job)
    assert st.calls == [] and {r.status for r in results} == {"skipped"}


def test_changed_parameters_rerun_from_the_affected_stage(station):
    st, params = station
    job = st.new_job(params, "k")
    st.run(job)
    st.calls.clear()
    st.run(job, changes={"strips": 20})
    assert st.calls == ["foliate", "layout"]
    assert (job.dir / "foliate" / "strips.json").read_text() == "20"
    st.calls.clear()
    st.run(job, from_stage="mesh")
    assert st.calls == ["mesh", "foliate", "layout"]


def test_a_changed_artifact_is_redone_with_everything_after_it(station):
    st, params = station
    job = st.new_job(params, "m")
    st.run(job)
    st.calls.clear()
    (job.dir / "mesh.ply").write_text("edited by hand")
    st.run(job)
    assert st.calls == ["mesh", "foliate", "layout"]
    reasons = [h["reason"] for h in job.history()]
    assert any("mesh.ply has changed" in r for r in reasons)


def test_failure_faults_the_job_and_only_resume_resets_it(station):
    st, params = station
    job = st.new_job(params, "n")
    st.fail = "mesh"
    with pytest.raises(InputError, match="mesh broke"):
        st.run(job)
    assert job.state is State.FAULT
    assert job.status()["fault"] == "mesh failed: mesh broke on purpose"
    assert job.stage("mesh")["status"] == "failed"
    st.fail = None
    with pytest.raises(JobStateError, match="in fault"):
        st.run(job)
    st.calls.clear()
    st.run(job, resume=True)
    assert st.calls == ["mesh", "foliate", "layout"]
    assert job.state is State.READY_TO_CUT
    assert ("fault", "idle", "reset by rig resume") in [(h["from"], h["to"], h["reason"]) for h in job.history()]


def test_a_job_left_working_by_a_dead_process(station):
    st, params = station
    job = st.new_job(params, "p")
    job.move(State.CALIBRATING, "started")  # as if a process had died here (no owner recorded)
    with pytest.raises(JobStateError, match="left calibrating"):
        st.run(job)
    st.run(job, resume=True)
    assert st.calls[0] == "calibrate" and job.state is State.READY_TO_CUT
    hist = [(h["from"], h["to"]) for h in job.history()]
    assert hist[1:3] == [("calibrating", "fault"), ("fault", "idle")]


def test_interrupt_aborts_to_idle(station):
    st, params = station
    job = st.new_job(params, "q")

    def interrupted(*a):
        raise KeyboardInterrupt

    st.replace_run("scan", interrupted)
    with pytest.raises(KeyboardInterrupt):
        st.run(job)
    assert job.state is State.IDLE
    assert job.history()[-1]["reason"] == "abort: operator interrupted scan"


class FakeTerminal:
    """A text stream that says it is a terminal (rich then draws bars on it)."""

    def __init__(self):
        import io

        self.buffer = io.StringIO()

    def write(self, text):
        return self.buffer.write(text)

    def flush(self):
        pass

    def isatty(self):
        return True


def test_progress_bars_only_on_a_terminal_and_never_with_json():
    import io

    from rig.progress import ProgressReporter

    term = FakeTerminal()
    rep = ProgressReporter(None, stream=term)
    assert rep.enabled
    with rep.stage("scan") as progress:
        progress(0.5, "view 2 of 4")
    rep.message("scan: done")
    out = term.buffer.getvalue()
    assert "scan" in out and "100%" in out and "scan: done" in out
    plain = io.StringIO()
    rep = ProgressReporter(None, stream=plain)
    assert not rep.enabled
    with rep.stage("mesh") as progress:
        progress(0.5, "remeshing")
    rep.message("mesh: done")
    assert plain.getvalue() == "mesh: done\n"  # no bar codes in a log file
    quiet = ProgressReporter(False, stream=FakeTerminal())  # --json
    assert not quiet.enabled


def test_no_cut_then_cut_later(station):
    st, params = station
    job = st.new_job(params, "r")  # the fixture's jobs have cut=False
    st.run(job)
    assert job.state is State.READY_TO_CUT and "cut" not in st.calls
    st.calls.clear()
    st.run(job, changes={"cut": True})
    assert st.calls == ["cut"] and job.state is State.DONE
    assert [(h["from"], h["to"]) for h in job.history()][-2:] == [("ready_to_cut", "cutting"), ("cutting", "done")]
    st.calls.clear()
    st.run(job)
    assert st.calls == [] and job.state is State.DONE


def test_paper_jobs_end_done_without_a_cut(station):
    st, params = station
    job = st.new_job(dict(params, paper="a4", cut=True), "s")
    st.run(job)
    assert "cut" not in st.calls and job.state is State.DONE
    assert job.history()[-1]["reason"] == "no cutting asked: sheets are for paper"


def test_a_stage_run_on_its_own_is_recorded_and_resume_goes_on(station):
    st, params = station
    job = st.new_job(params, "alone")
    st.run(job)
    assert job.state is State.READY_TO_CUT
    st.calls.clear()
    # `rig mesh JOB --target-vertices N`: the mesh again, with the new parameter, and nothing after
    results = st.run(job, from_stage="mesh", changes={"target_vertices": 5000}, stop_after="mesh")
    assert st.calls == ["mesh"] and [r.stage for r in results if r.status == "ran"] == ["mesh"]
    assert job.state is State.IDLE
    assert job.params["target_vertices"] == 5000
    assert "stopped after mesh" in job.history()[-1]["reason"]
    assert job.stage("foliate") is None and job.stage("layout") is None   # they depend on the mesh
    st.calls.clear()
    st.run(job)      # resume: the new mesh counts, the later stages run on it
    assert st.calls == ["foliate", "layout"] and job.state is State.READY_TO_CUT


def test_a_stage_run_on_its_own_runs_what_it_needs_first(station):
    st, params = station
    job = st.new_job(params, "fresh")
    st.run(job, stop_after="mesh")
    assert st.calls == ["calibrate", "scan", "mesh"] and job.state is State.IDLE
    st.calls.clear()
    st.run(job, stop_after="mesh")      # complete already: nothing redone, the state kept
    assert st.calls == [] and job.state is State.IDLE
    with pytest.raises(InputError, match="unknown stage"):
        st.run(job, stop_after="polish")


def test_layout_nesting_options_rerun_only_the_layout(station):
    from rig.station import stage_params
    st, params = station
    # a fast layout records exactly what layouts recorded before the nesting options existed,
    # so jobs laid out then stay complete
    assert set(stage_params(params, "layout")) == {"sheet", "margin", "spacing", "material", "paper"}
    assert stage_params({**params, "nest_seconds": 5.0}, "layout") == stage_params(params, "layout")
    thorough = stage_params({**params, "nest": "thorough"}, "layout")
    assert thorough["nest"] == "thorough" and thorough["nest_seconds"] == 60.0
    job = st.new_job(params, "n")
    st.run(job)
    st.calls.clear()
    st.run(job, changes={"nest_seconds": 10.0})     # no effect on a fast layout
    assert st.calls == []
    st.run(job, changes={"nest": "thorough"})
    assert st.calls == ["layout"]
    st.calls.clear()
    st.run(job, changes={"nest_seconds": 20.0})     # now it matters
    assert st.calls == ["layout"]


def test_min_width_is_a_foliate_parameter(station):
    from rig.station import stage_params
    st, params = station
    # Declared by rig/stages/foliate.py: paper's 3 mm by default, and a change re-runs the strips.
    assert params["min_width_mm"] == 3.0 and stage_params(params, "foliate")["min_width_mm"] == 3.0
    job = st.new_job(params, "w")
    st.run(job)
    st.calls.clear()
    st.run(job, changes={"min_width_mm": 0.0})
    assert st.calls == ["foliate", "layout"]


def test_even_widths_is_a_foliate_parameter(station):
    from rig.station import stage_params
    st, params = station
    # Declared by rig/stages/foliate.py: the spread target 3 by default, recorded only when changed,
    # so a job foliated before the option (no even_widths in its record) stays complete.
    assert params["even_widths"] == 3.0
    assert "even_widths" not in stage_params(params, "foliate")
    older = {k: v for k, v in params.items() if k != "even_widths"}
    assert stage_params(older, "foliate") == stage_params(params, "foliate")
    assert stage_params({**params, "even_widths": 0.0}, "foliate")["even_widths"] == 0.0
    job = st.new_job(params, "e")
    st.run(job)
    st.calls.clear()
    st.run(job, changes={"even_widths": 3.0})       # the default again: nothing to redo
    assert st.calls == []
    st.run(job, changes={"even_widths": 0.0})       # off: the strips are cut again
    assert st.calls == ["foliate", "layout"]
    st.calls.clear()
    st.run(job, changes={"even_widths": 3.0})       # and back on
    assert st.calls == ["foliate", "layout"]


def test_the_foliate_stage_hands_even_widths_on(station, monkeypatch):
    import rig.foliating
    from rig.stages.foliate import STAGE
    st, params = station
    st.replace_run("foliate", STAGE.run)     # the real stage, over a stand-in foliate()
    got = []

    def foliate(mesh_path, out_dir, **kw):
        got.append(kw["even_widths"])
        out_dir.mkdir()
        (out_dir / "strips.json").write_text("{}")
        return {}

    monkeypatch.setattr(rig.foliating, "foliate", foliate)
    st.run(st.new_job({**params, "even_widths": 2.5}, "a"))
    # a job made before the option has no even_widths at all: the default
    st.run(st.new_job({k: v for k, v in params.items() if k != "even_widths"}, "b"))
    assert got == [2.5, 3.0]


class _Handed(Exception):
    """Raised by a stand-in once it has what the console handed it."""


def test_run_and_resume_hand_even_widths_to_the_job(tmp_path, monkeypatch, capsys):
    import rig.commands.run
    from rig.cli import main
    obj = tmp_path / "object.ply"
    obj.write_text("ply\n")
    jobs = tmp_path / "jobs"
    handed = {}

    def run_new_job(args, config, store, params):
        handed["run"] = params["even_widths"]
        raise _Handed

    def station_run(self, job, from_stage=None, changes=None, **kw):
        handed["resume"] = changes["even_widths"]
        raise _Handed

    monkeypatch.setattr(rig.commands.run, "run_new_job", run_new_job)
    monkeypatch.setattr(Station, "run", station_run)
    with pytest.raises(_Handed):
        main(["run", "--object", str(obj), "--sim", "--jobs", str(jobs), "--even-widths", "0"])
    JobStore(jobs).create("j", params={})
    with pytest.raises(_Handed):
        main(["resume", "j", "--jobs", str(jobs), "--even-widths", "2.5"])
    assert handed == {"run": 0.0, "resume": 2.5}
    # a ratio below 1 is refused before any job is made or changed
    for command in (["run", "--object", str(obj), "--sim"], ["resume", "j"]):
        with pytest.raises(SystemExit) as exc:
            main(command + ["--jobs", str(jobs), "--even-widths", "0.5"])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and "--even-widths: must be a ratio of at least 1" in err
        assert "Traceback" not in err


# --- errors name the job's files, never the stage's staging folder ---------------------------------

def test_a_stage_error_names_the_jobs_files_not_the_staging_folder(station):
    """A stage reads its inputs through links in ``JOB/.stage-NAME`` and writes there: whatever
    its error says of that folder (path, message, hint) reaches the operator and the job record as
    the job's own files."""
    st, params = station
    job = st.new_job(params, "s")

    def broken_mesh(ctx):
        with ctx.staging() as (tmp, promoted):
            raise InputError(f"{tmp / 'views' / '03' / 'cloud.ply'} holds no points", path=tmp / "views",
                             hint=f"re-scan, or remove {tmp / 'views' / '03'}")

    st.replace_run("mesh", broken_mesh)
    with pytest.raises(InputError) as caught:
        st.run(job)
    exc, views = caught.value, job.dir / "views"
    assert exc.path == str(views)
    assert exc.message == f"{views / '03' / 'cloud.ply'} holds no points"
    assert exc.hint == f"re-scan, or remove {views / '03'}"
    assert ".stage-" not in str(exc) and str(exc).startswith(f"{views}: {views / '03' / 'cloud.ply'}")
    status = job.status()
    assert status["fault"] == f"mesh failed: {views}: {views / '03' / 'cloud.ply'} holds no points"
    [mesh] = [s for s in status["stages"] if s["stage"] == "mesh"]
    assert mesh["error"] == str(exc)


def _job_with_strips(root, strips_text):
    """A job of a jobs store whose stages up to foliate are recorded done, its strips.json being
    ``strips_text``: ``rig resume`` runs the real layout on it."""
    from rig.station import stage_params

    obj = root / "object.ply"
    obj.write_text("ply\n")
    store = JobStore(root / "jobs")
    params = job_params(load_config(sim=True), object_path=obj, sim=True, cut=False)
    job = store.create("bad", params=params)
    for rel, text in (("calibration.json", "{}"), ("scan.json", "{}"), ("views/00/cloud.ply", "ply\n"),
                      ("mesh.ply", "ply\n"), ("foliate/strips.json", strips_text)):
        (job.dir / rel).parent.mkdir(parents=True, exist_ok=True)
        (job.dir / rel).write_text(text)
    for stage, artifacts in (("calibrate", ["calibration.json"]), ("scan", ["views", "scan.json"]),
                             ("mesh", ["mesh.ply"]), ("foliate", ["foliate"])):
        job.stage_started(stage, stage_params(params, stage))
        job.stage_finished(stage, artifacts=artifacts)
    store.close()
    return root / "jobs", job.dir


@pytest.mark.parametrize("strips_text", ['{"schema": "leafweave.strips/1", "strips": [tru', "[]"])
def test_a_bad_strips_file_is_named_as_the_jobs_file(tmp_path, capsys, strips_text):
    """A corrupted (or empty) strips.json fed to the real layout by `rig resume`: the message, the
    job record and the fault name JOB/foliate/strips.json, not .stage-layout/foliate/strips.json."""
    import json

    from rig.cli import main

    jobs, folder = _job_with_strips(tmp_path, strips_text)
    assert main(["resume", "bad", "--jobs", str(jobs)]) == InputError.exit_code
    err = capsys.readouterr().err
    strips = folder / "foliate" / "strips.json"
    assert f"rig resume: error: {strips}: " in err, err
    assert ".stage-" not in err and "Traceback" not in err
    assert main(["status", "bad", "--jobs", str(jobs), "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["state"] == "fault" and status["fault"].startswith(f"layout failed: {strips}: ")
    [layout] = [s for s in status["stages"] if s["stage"] == "layout"]
    assert layout["status"] == "failed" and layout["error"].startswith(f"{strips}: ")
    assert ".stage-" not in json.dumps(status)
    assert not (folder / "sheets").exists()  # nothing half-made reaches the job
