"""The station's defaults, end to end, as a new user meets them (issue 23).

The web console's first press of Start (the ring sample, nothing changed: empty ``params``) and
``rig run --object <the ring sample's mesh> --sim`` with no strip options must both end ``done``
with the cut: every sheet's G-code streamed to the emulated controller and acknowledged to its last
line. Both run every default, the camera and the mesh too (``rig run`` only lets the emulated laser
run faster): before the strips' contract the ring's smaller camera or mesh ended in valid sheets and
the defaults did not (layout: strip 23 (h20-2b) "outline2d" crosses itself). About 3 to 4 minutes
each.

Checked as a person would: the job record (``rig status --json`` / the API's status document),
cut.json and the sheets' files on disk, by their own measure.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from tests.rig.web.test_browser import station  # noqa: F401  (the web tests' server and emulated machine)

pytestmark = pytest.mark.slow

def _check_done_with_the_cut(status: dict, job_dir, *, simulated: bool) -> None:
    """The job is done, its cut streamed to the end, and its files are there.

    ``simulated``: whether the cut went to the job's own emulator (``rig run --sim``) rather than to
    the station's configured controller (the web tests' emulated machine stands in for a real one).
    """
    stages = {s["stage"]: s for s in status["stages"]}
    assert status["state"] == "done", (status["state"], status["fault"],
                                       {name: s["error"] for name, s in stages.items() if s["error"]})
    assert status["fault"] is None and status["owner_pid"] is None
    assert [stages[name]["status"] for name in ("scan", "mesh", "foliate", "layout", "cut")] == ["done"] * 5
    gcode = sorted((job_dir / "sheets").glob("sheet_*.gcode"))
    assert gcode and all((job_dir / "sheets" / f"{g.stem}.svg").is_file() for g in gcode)
    assert (job_dir / "sheets" / "sheets.pdf").is_file()
    assert status["cut"], "no sheet was streamed"
    assert sorted(Path(f["file"]).name for f in status["cut"]) == [g.name for g in gcode]
    for f in status["cut"]:
        assert f["done"] and f["lines"] > 0 and f["last_acked"] == f["lines"], f
    cut = json.loads((job_dir / "cut.json").read_text())
    assert cut["simulated"] is simulated and cut["sheets"]


def test_the_web_consoles_first_start_of_the_ring_sample_ends_done_with_the_cut(station):  # noqa: F811
    import httpx

    url, store, grbl, io = station
    made = httpx.post(url + "/api/jobs", json={"object": "sample:ring", "params": {}}, timeout=30)
    assert made.status_code == 201, made.text
    job_id = made.json()["id"]
    deadline = time.monotonic() + 1500
    while True:
        status = httpx.get(f"{url}/api/jobs/{job_id}", timeout=30).json()
        if status["state"] in ("done", "fault") or (status["owner_pid"] is None and status["state"] == "idle"
                                                     and status["history"]):
            break
        assert time.monotonic() < deadline, f"the job is still {status['state']} after 1500 s"
        time.sleep(1.0)
    job = store.job(job_id)
    # the job ran on the station's defaults: empty params changed nothing
    from rig.config import load_config
    defaults = load_config(None, sim=True).job
    assert {k: job.params[k] for k in ("views", "strips", "strips_v", "size_mm", "target_vertices")} == \
        {k: defaults[k] for k in ("views", "strips", "strips_v", "size_mm", "target_vertices")}
    _check_done_with_the_cut(status, job.dir, simulated=False)


def test_rig_run_of_the_ring_sample_with_no_strip_options_ends_done_with_the_cut(tmp_path, capsys):
    from rig.cli import main
    from rig.commands.demo import sample_mesh

    ring = sample_mesh("ring", tmp_path)
    jobs = tmp_path / "jobs"
    # Every default, camera and mesh too: a smaller camera (0.5) with the default mesh, or with a
    # 2000-vertex mesh, passes today (the strips of that mesh happen to be valid), so it would not
    # be the job a new user runs. Only the emulated laser runs faster (200 times real time).
    code = main(["run", "--object", str(ring), "--sim", "--jobs", str(jobs), "--name", "ring", "--json",
                 "--sim-time-scale", "200"])
    err = capsys.readouterr().err
    assert code == 0, err[-2000:]
    assert main(["status", "ring", "--jobs", str(jobs), "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    from rig.config import load_config
    defaults = load_config(None, sim=True).job
    assert {k: status["params"][k] for k in ("views", "strips", "strips_v", "size_mm")} == \
        {k: defaults[k] for k in ("views", "strips", "strips_v", "size_mm")}
    assert status["params"]["width_mm"] is None
    _check_done_with_the_cut(status, jobs / "ring", simulated=True)
