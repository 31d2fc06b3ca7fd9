"""SIGKILL the station during scanning, during foliation and during cutting; `rig resume` finishes.

One job goes through all three crashes (so the pipeline runs once): ``rig run`` is killed while
scanning, ``rig resume`` is killed while foliating, the next ``rig resume`` is killed mid-cut, and
the last one finishes. After each crash no completed stage is redone (its record, start time and
checksums are unchanged). The GRBL emulator runs here, in the test process, so it outlives the
killed station exactly as a controller outlives its host: its execution log is the truth. It must
show every G-code line executed, in order, none skipped; only the line in flight at the kill may
run twice; the lines between are the resume preamble, which never burns.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fabricate.cutting import read_gcode
from geometry.errors import InputError
from rig.jobstore import JobStore
from sim.grbl_emulator import GrblEmulator
from tests.waiting import wait_until

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
JOB = "crash"


def rig(*args, out, err=subprocess.STDOUT):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "rig.cli", *args], cwd=ROOT, env=env,
                            stdout=out, stderr=err, start_new_session=True)


def wait_for(store, proc, predicate, what, log, timeout=240.0):
    """Poll the job record until ``predicate(job)``; fail if the process ends first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            job = store.job(JOB)
            if predicate(job):
                return job
        except InputError:
            pass  # not created yet
        if proc.poll() is not None:
            pytest.fail(f"rig ended (exit {proc.returncode}) before {what}:\n{Path(log).read_text()[-3000:]}")
        time.sleep(0.02)
    proc.kill()
    pytest.fail(f"timed out waiting for {what}")


def acked(job):
    progress = job.gcode_progress()
    return progress[0]["last_acked"] if progress else 0


def resumed_from(executed, texts, *, resumed_at, max_repeat):
    """Check a controller log against the program: a first run, a way back, the rest of the program.

    ``executed``: the emulator's log; lines a reset discarded before they moved (or, for a modal
    line waiting for the planner to empty, before it was applied) do not count. ``resumed_at``:
    when the resuming host opened the port (the emulator's monotonic clock); lines that started
    before it are the first run's.
    Returns ``(a, r, between)``: the first run executed ``texts[:a]``, the resumed run executed
    ``texts[r:]`` with ``a - max_repeat <= r <= a`` (nothing skipped, at most ``max_repeat`` lines
    twice), and ``between`` are the lines in between, none of which burned.

    The split comes from the clock, not from matching texts: the way back starts with ``M5``, the
    line that also follows every outline's last cut, so a first run that stopped just before an
    ``M5`` would otherwise seem to have run one line further (and its re-run last cut to burn on
    the way back).
    """
    ran = [e for e in executed if e.kind in ("modal", "dwell", "motion") and e.t_start is not None]
    a = sum(1 for e in ran if e.t_start < resumed_at)
    assert all(e.t_start < resumed_at for e in ran[:a]), "the log is not in execution order"
    assert [e.text for e in ran[:a]] == texts[:a], "the first run did not follow the program"
    rest = ran[a:]
    for r in range(max(a - max_repeat, 0), a + 1):  # the longest tail that matches
        tail = texts[r:]
        if len(rest) >= len(tail) and [e.text for e in rest[len(rest) - len(tail):]] == tail:
            between = rest[:len(rest) - len(tail)]
            for e in between:  # the way back to the resume point never burns
                if e.kind == "motion":
                    assert e.rapid and e.laser[0] == "M5", (e.text, e.laser)
            return a, r, between
    pytest.fail(f"after line {a} the log does not continue the program within {max_repeat} lines: "
                f"{[e.text for e in rest[:10]]}")


def connected_after(emulator, n_events):
    """When a host first opened the port after the emulator's first ``n_events`` events."""
    return next(t for t, what in emulator.events[n_events:] if what == "connected")


def kill(proc):
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def records(job, stages):
    return {s: (job.stage(s)["status"], job.stage(s)["started"], job.stage(s)["finished"], job.artifacts(s))
            for s in stages}


def test_resumed_from_splits_at_the_reconnect_not_at_the_first_mismatch():
    """The first run stopped after an outline's last cut (the next program line is ``M5``); the
    resume re-runs that cut after a way back that also starts with ``M5``."""
    from sim.grbl_emulator import ExecutedLine

    texts = ["M5", "G0X1Y1", "M4S250", "G1X2Y1", "G1X2Y2", "M5", "G0X5Y5", "M4S250", "G1X6Y5", "M5"]

    def line(i, text, t, laser):
        kind = "motion" if text.startswith("G") and "X" in text else "modal"
        return ExecutedLine(i, text, kind, t, t, laser, text.startswith("G0"), (0, 0, 0), (0, 0, 0))

    off, on = ("M5", 0.0), ("M4", 250.0)
    first = [line(i, t, float(i), on if 3 <= i <= 4 else off) for i, t in enumerate(texts[:5])]
    way_back = ["M5", "G21G90", "G0X2Y1", "S250", "M4"]
    second = [line(10 + i, t, 10.0 + i, off) for i, t in enumerate(way_back)]
    second += [line(20 + i, t, 20.0 + i, on if t.startswith("G1") else off) for i, t in enumerate(texts[4:])]
    a, r, between = resumed_from(first + second, texts, resumed_at=9.5, max_repeat=1)
    assert (a, r) == (5, 4) and [e.text for e in between] == way_back


def test_kill_during_scan_foliation_and_cut_then_resume(tmp_path):
    from geometry.mesh_io import write_ply
    from sim.samples import sample_object

    obj = tmp_path / "ring.ply"
    write_ply(obj, *sample_object("ring"))
    jobs = tmp_path / "jobs"
    emulator = GrblEmulator(time_scale=40.0, settings={30: 1000, 32: 1, 130: 600.0, 131: 400.0})
    url = emulator.start_socket()
    store = None
    try:
        # 1. killed while scanning: one view written into the staging folder, the scan unfinished
        log1 = tmp_path / "run.log"
        with open(log1, "w") as out:
            p = rig("run", "--object", str(obj), "--sim", "--jobs", str(jobs), "--name", JOB, "--port", url,
                    "--views", "4", "--camera-scale", "0.4", "--no-calibrate", "--target-vertices", "2000",
                    "--closed", "--strips", "6", "--strips-v", "6", out=out)
            while not (jobs / "jobs.sqlite").exists():
                assert p.poll() is None, log1.read_text()
                time.sleep(0.02)
            store = JobStore(jobs)
            wait_for(store, p, lambda j: j.state.value == "scanning"
                     and (j.dir / ".stage-scan" / "views" / "00" / "cloud.ply").exists(), "scanning", log1)
            kill(p)
        job = store.job(JOB)
        assert job.state.value == "scanning" and job.stage("scan")["status"] == "running"
        assert job.artifacts("scan") == {} and not (job.dir / "views").exists()

        # 1b. resume, then `rig abort` while it scans: the stage stops, the job goes to idle
        log1b = tmp_path / "resume0.log"
        with open(log1b, "w") as out:
            p = rig("resume", JOB, "--jobs", str(jobs), out=out)
            wait_for(store, p, lambda j: j.state.value == "scanning" and j.owner() is not None
                     and (j.dir / ".stage-scan" / "views" / "00" / "cloud.ply").exists(), "scanning", log1b)
            done = subprocess.run([sys.executable, "-m", "rig.cli", "abort", JOB, "--jobs", str(jobs)], cwd=ROOT,
                                  capture_output=True, text=True, timeout=60)
            assert done.returncode == 0, done.stderr
            assert p.wait(timeout=30) == 130, log1b.read_text()[-3000:]
        job = store.job(JOB)
        assert job.state.value == "idle" and job.history()[-1]["reason"] == "abort: rig abort during scan"
        assert job.stage("scan")["status"] == "failed" and job.artifacts("scan") == {}
        assert ("scanning", "fault") in [(h["from"], h["to"]) for h in job.history()]  # the SIGKILL of step 1

        # 2. resume, killed while foliating
        log2 = tmp_path / "resume1.log"
        with open(log2, "w") as out:
            p = rig("resume", JOB, "--jobs", str(jobs), out=out)
            wait_for(store, p, lambda j: j.state.value == "foliating", "foliating", log2)
            kill(p)
        job = store.job(JOB)
        before = records(job, ["scan", "mesh"])
        assert all(r[0] == "done" for r in before.values())
        assert job.stage("foliate")["status"] == "running" and not (job.dir / "foliate").exists()

        # 3. resume, killed mid-cut (about a third of the first sheet acknowledged)
        log3 = tmp_path / "resume2.log"
        with open(log3, "w") as out:
            p = rig("resume", JOB, "--jobs", str(jobs), out=out)
            j = wait_for(store, p, lambda j: j.state.value == "cutting" and j.gcode_progress()
                         and j.gcode_progress()[0]["last_acked"] > j.gcode_progress()[0]["lines"] // 3,
                         "a third of the cut", log3)
            kill(p)
        text3 = log3.read_text()
        assert "scan: complete already" in text3 and "mesh: complete already" in text3
        job = store.job(JOB)
        assert records(job, ["scan", "mesh"]) == before
        before.update(records(job, ["foliate", "layout"]))
        at_kill = job.gcode_progress()[0]
        assert 0 < at_kill["last_acked"] <= at_kill["last_sent"] < at_kill["lines"]

        # 4. the last resume finishes the job
        log4, json4 = tmp_path / "resume3.log", tmp_path / "resume3.json"
        n_events4 = len(emulator.events)
        with open(log4, "w") as err, open(json4, "w") as out:
            p = rig("resume", JOB, "--jobs", str(jobs), "--json", out=out, err=err)
            assert p.wait(timeout=300) == 0, log4.read_text()[-3000:]
        text4 = log4.read_text()
        job = store.job(JOB)
        assert job.state.value == "done"
        assert records(job, ["scan", "mesh", "foliate", "layout"]) == before  # nothing redone
        for stage in ("scan", "mesh", "foliate", "layout"):
            assert f"{stage}: complete already" in text4
        history = [(h["from"], h["to"]) for h in job.history()]
        assert ("cutting", "fault") in history and history[-1] == ("cutting", "done")
        assert all(f["done"] for f in job.gcode_progress())

        # The emulator's log: every line, in order, none skipped, only the in-flight one twice.
        files = [job.dir / f["file"] for f in job.gcode_progress()]
        program = [(f, n, t) for f in files for n, t in read_gcode(f)["lines"]]
        texts = [t for _, _, t in program]
        emulator.wait_idle(timeout=30)
        a, resumed, between = resumed_from(emulator.executed_lines(), texts,
                                           resumed_at=connected_after(emulator, n_events4), max_repeat=1)
        assert 0 < a < len(texts), "the first run should have stopped part-way"
        assert 0 < len(between) <= 8
        assert any(e.kind == "motion" for e in between)  # it moves back to where the line starts
        _, number, _ = program[resumed]
        assert f"from line {number}" in text4, text4[-2000:]
        assert emulator.rx_overflows == 0
        summary = json.loads(json4.read_text())
        assert summary["state"] == "done"
        assert {s["stage"]: s["this_run"] for s in summary["stages"]}["cut"] == "ran"
        assert summary["cut_resumed"][0]["line"] == number

        # 5. Ctrl-C while cutting: the first pauses (feed hold), the second aborts (laser off)
        log5 = tmp_path / "recut.log"
        with open(log5, "w") as out:
            p = rig("resume", JOB, "--jobs", str(jobs), "--from", "cut", out=out)
            wait_for(store, p, lambda j: j.state.value == "cutting" and acked(j) > 50,
                     "the re-cut", log5)
            n_events = len(emulator.events)
            os.kill(p.pid, signal.SIGINT)
            wait_for(store, p, lambda j: j.state.value == "paused", "the pause", log5, timeout=10)
            # the job says paused once the feed hold is written: the controller holds a moment later
            assert wait_until(lambda: emulator.snapshot()["state"].startswith("Hold"), 5.0)
            os.kill(p.pid, signal.SIGINT)
            assert p.wait(timeout=30) == 130, log5.read_text()[-2000:]
        job = store.job(JOB)
        assert job.state.value == "idle"
        assert job.history()[-1]["reason"] == "abort: aborted by the operator (laser off) during cut"
        events = [w for _, w in emulator.events[n_events:]]
        assert events[0] == "hold" and "reset" in events
        assert "resumed" not in log5.read_text()

        # 6. rig abort while cutting: the same safe stop, from another console
        log6 = tmp_path / "recut2.log"
        n_exec6 = len(emulator.executed)
        with open(log6, "w") as out:
            p = rig("resume", JOB, "--jobs", str(jobs), "--from", "cut", out=out)
            wait_for(store, p, lambda j: j.state.value == "cutting" and acked(j) > 50,
                     "the second re-cut", log6)
            n_events = len(emulator.events)
            done = subprocess.run([sys.executable, "-m", "rig.cli", "abort", JOB, "--jobs", str(jobs)], cwd=ROOT,
                                  capture_output=True, text=True, timeout=60)
            assert done.returncode == 0, done.stderr
            assert "cutting -> idle" in done.stdout
            assert p.wait(timeout=30) == 130
        events = [w for _, w in emulator.events[n_events:]]
        assert "hold" in events and "reset" in events[events.index("hold"):]
        assert store.job(JOB).state.value == "idle"

        # 7. resume after the abort: the reset flushed the planner, so it resumes before the lines
        # still queued there; the log again shows nothing skipped
        log7 = tmp_path / "after_abort.log"
        n_events7 = len(emulator.events)
        with open(log7, "w") as out:
            p = rig("resume", JOB, "--jobs", str(jobs), out=out)
            assert p.wait(timeout=300) == 0, log7.read_text()[-3000:]
        assert "held or reset" in log7.read_text()
        emulator.wait_idle(timeout=30)
        assert store.job(JOB).state.value == "done"
        program_first_file = [t for f, _, t in program if f == files[0]]
        # at most the planner's 15 blocks, the RX buffer's lines and the oks in flight run twice
        a, r, _ = resumed_from(emulator.executed_lines()[n_exec6:], texts,
                               resumed_at=connected_after(emulator, n_events7), max_repeat=40)
        assert 0 < a < len(program_first_file) and r <= a
    finally:
        emulator.close()
        if store is not None:
            store.close()
