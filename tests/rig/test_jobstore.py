"""The job store: records survive reopening, checksums catch changed artifacts, moves are checked."""
from __future__ import annotations

import os
import sqlite3
import subprocess
import sys

import pytest

from geometry.errors import InputError, JobStateError
from rig.jobstore import STAGES, JobStore, file_sha256, open_job, process_alive
from rig.state_machine import State


def test_wal_mode_and_job_folder(tmp_path):
    store = JobStore(tmp_path / "jobs")
    job = store.create("vase")
    assert job.dir == (tmp_path / "jobs" / "vase").resolve() and job.dir.is_dir()
    assert job.state is State.IDLE
    mode = sqlite3.connect(store.db_path).execute("PRAGMA journal_mode").fetchone()[0]
    assert mode == "wal"


def test_transitions_are_stored_with_reasons_and_illegal_ones_refused(tmp_path):
    store = JobStore(tmp_path)
    job = store.create("a")
    job.move(State.SCANNING, "calibration file exists")
    with pytest.raises(JobStateError, match="illegal transition scanning -> cutting"):
        job.move(State.CUTTING, "skip ahead")
    job.move(State.FAULT, "camera unplugged")
    store.close()
    job = JobStore(tmp_path).job("a")  # a fresh connection sees everything
    assert job.state is State.FAULT
    assert [(h["from"], h["to"], h["reason"]) for h in job.history()] == [
        ("idle", "scanning", "calibration file exists"), ("scanning", "fault", "camera unplugged")]
    assert job.status()["fault"] == "camera unplugged"


def test_stage_records_checksums_and_detects_changes(tmp_path):
    job = JobStore(tmp_path).create("b")
    (job.dir / "views" / "00").mkdir(parents=True)
    (job.dir / "views" / "00" / "cloud.ply").write_bytes(b"points")
    (job.dir / "views" / "00" / ".cloud.ply.tmp-x.ply").write_bytes(b"half")  # interrupted write
    (job.dir / "scan.json").write_text("{}")
    params = {"views": 4, "seed": 1}
    job.stage_started("scan", params)
    assert job.stage_complete("scan", params) == (False, "last run running")
    job.stage_finished("scan", artifacts=["views", "scan.json"], summary={"timings_s": {"total": 1.5}})
    arts = job.artifacts("scan")
    assert sorted(arts) == ["scan.json", "views/00/cloud.ply"]
    assert arts["views/00/cloud.ply"]["sha256"] == file_sha256(job.dir / "views/00/cloud.ply")
    assert job.stage_complete("scan", params)[0]
    assert job.stage_complete("scan", {"views": 5, "seed": 1}) == (False, "parameters changed")
    (job.dir / "views" / "00" / "cloud.ply").write_bytes(b"pointz")  # same size, other bytes
    ok, why = job.stage_complete("scan", params)
    assert not ok and "views/00/cloud.ply has changed" in why
    (job.dir / "scan.json").unlink()
    assert "scan.json is missing" in job.stage_complete("scan", params)[1]
    job.invalidate(["scan"])
    assert job.stage("scan") is None and job.artifacts("scan") == {}


def test_gcode_progress_sent_and_acked(tmp_path):
    job = JobStore(tmp_path).create("c")
    job.gcode_files([("sheets/sheet_01.gcode", 100), ("sheets/sheet_02.gcode", 50)])
    for n in range(1, 41):
        job.line_sent("sheets/sheet_01.gcode", n)
    for n in range(1, 31):
        job.line_acked("sheets/sheet_01.gcode", n)
    job.line_sent("sheets/sheet_01.gcode", 5)  # never goes backwards
    p = job.gcode_progress()
    assert p[0].pop("at") > 0
    assert p[0] == {"file": "sheets/sheet_01.gcode", "lines": 100, "last_sent": 40, "last_acked": 30,
                    "done": False}
    assert p[1]["last_sent"] == 0
    job.file_done("sheets/sheet_01.gcode")
    assert job.gcode_progress()[0]["done"] and job.gcode_progress()[0]["last_acked"] == 100
    job.gcode_files([("sheets/sheet_01.gcode", 100), ("sheets/sheet_02.gcode", 50)])  # re-register
    assert job.gcode_progress()[0]["done"]  # progress kept


def test_status_schema(tmp_path):
    job = JobStore(tmp_path).create("d", params={"object": "torus"})
    status = job.status()
    assert status["schema"] == "leafweave.job-status/1"
    assert set(status) == {"schema", "job", "dir", "state", "fault", "owner_pid", "created", "updated",
                           "params", "stages", "cut", "history"}
    assert [s["stage"] for s in status["stages"]] == list(STAGES)
    assert all(s["status"] == "pending" for s in status["stages"])
    assert status["params"] == {"object": "torus"}


def test_open_job_by_id_or_folder_and_clear_errors(tmp_path):
    store = JobStore(tmp_path / "jobs")
    store.create("e")
    s2, job = open_job("e", tmp_path / "jobs")
    assert job.id == "e"
    s3, job = open_job(str(tmp_path / "jobs" / "e"))
    assert job.id == "e"
    with pytest.raises(InputError, match="no job 'nope'"):
        open_job("nope", tmp_path / "jobs")
    with pytest.raises(InputError, match="recent jobs: e"):
        store.job("nope")
    with pytest.raises(JobStateError, match="exists already"):
        store.create("e")
    with pytest.raises(InputError, match="not a valid folder name"):
        store.create("../escape")
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        JobStore(tmp_path / "file")


def test_claim_refuses_a_live_owner_and_ignores_a_dead_one(tmp_path):
    job = JobStore(tmp_path).create("f")
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        job.claim(child.pid)
        assert job.owner() == child.pid
        with pytest.raises(JobStateError, match=f"process {child.pid}"):
            job.claim()
        child.kill()
        child.wait()
        assert not process_alive(child.pid, None) or job.owner() is None
        job.claim()  # the owner is dead: taking over is fine
        assert job.owner() == os.getpid()
        job.release()
        assert job.owner() is None
    finally:
        child.kill()


def test_every_transition_is_logged_with_its_reason(tmp_path, caplog):
    import logging

    job = JobStore(tmp_path).create("g")
    with caplog.at_level(logging.INFO, logger="rig.jobstore"):
        job.move(State.SCANNING, "operator pressed start")
    assert "job g: idle -> scanning (operator pressed start)" in caplog.text


def test_looking_never_creates_a_jobs_folder(tmp_path):
    with pytest.raises(InputError, match="no jobs here"):
        JobStore(tmp_path / "nowhere", create=False)
    assert not (tmp_path / "nowhere").exists()


def test_a_job_recorded_in_a_renamed_state_still_loads(tmp_path):
    """Older jobs say ``merging`` where the mesh stage's state is now ``meshing``."""
    store = JobStore(tmp_path)
    job = store.create("old")
    job.move(State.SCANNING, "scan")
    with store.transaction() as db:  # what the older code wrote
        db.execute("UPDATE jobs SET state='merging' WHERE id='old'")
        db.execute("INSERT INTO transitions VALUES ('old', 2, 'scanning', 'merging', 'scanned', 1.0)")
    store.close()
    job = JobStore(tmp_path).job("old")
    assert job.state is State.MESHING
    assert [h["to"] for h in job.history()] == ["scanning", "meshing"]
    job.move(State.FOLIATING, "meshed")  # and it moves on as any other
    assert job.status()["state"] == "foliating"


def test_notes_are_kept_until_their_stage_is_forgotten(tmp_path):
    job = JobStore(tmp_path).create("n")
    assert job.note("cut.connection_lost") is None
    job.set_note("cut.connection_lost", {"may_still_move": True, "last_sent": 12})
    assert JobStore(tmp_path).job("n").note("cut.connection_lost") == {"may_still_move": True, "last_sent": 12}
    job.invalidate(["layout"])
    assert job.note("cut.connection_lost") is not None  # another stage's records
    job.invalidate(["cut"])
    assert job.note("cut.connection_lost") is None
    job.set_note("cut.x", 1)
    job.set_note("cut.x", None)
    assert job.note("cut.x") is None
