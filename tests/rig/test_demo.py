"""`rig demo`, small and fast: calibrate, scan, mesh, foliate, lay out and cut, all simulated.

Checked against what a person would check: the exit code, every artifact on disk, every sheet's
G-code executed by the emulated controller (its lines all acknowledged), the pictures listed
exist, `rig status --json` and `rig jobs --json` describe the same job.
"""
from __future__ import annotations

import json
import os

import pytest

from rig.cli import main

pytestmark = pytest.mark.slow

SMALL = ["--views", "4", "--camera-scale", "0.5", "--target-vertices", "2000", "--strips", "6",
         "--strips-v", "6", "--sim-time-scale", "200", "--name", "small"]


def test_small_demo_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo_out"
    assert main(["demo", "--out", str(out), "--json", *SMALL]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["schema"] == "leafweave.job-summary/1" and summary["state"] == "done"
    assert [s["stage"] for s in summary["stages"]] == ["calibrate", "scan", "mesh", "foliate", "layout", "cut"]
    assert all(s["this_run"] == "ran" and s["seconds"] > 0 for s in summary["stages"])
    job = out / "small"
    for rel in ("calibration.json", "scan.json", "views/00/cloud.ply", "views/03/cloud.ply", "mesh.ply",
                "mesh.json", "foliate/strips.json", "foliate/report.json", "foliate/conformal.obj",
                "foliate/strips.svg", "sheets/sheets.pdf", "sheets/sheet_01.gcode", "sheets/sheet_01.svg",
                "sheets/sheet_01.dxf", "cut.json"):
        assert (job / rel).is_file(), rel
    assert (out / "samples" / "ring.ply").is_file()
    assert not list(job.glob(".stage-*")), "no staging folder is left behind"
    # every sheet was streamed to the end
    assert summary["cut"] and all(f["done"] and f["last_acked"] == f["lines"] for f in summary["cut"])
    cut = json.loads((job / "cut.json").read_text())
    assert cut["simulated"] and cut["sheets"]
    # pictures: the five kinds, each file there
    kinds = {p["what"].split(":")[0] for p in summary["pictures"]}
    assert {"scan views", "mesh", "foliation", "sheet", "weave preview"} <= kinds
    assert all(os.path.getsize(p["path"]) > 1000 for p in summary["pictures"])
    # the weave preview shows a plain weave: both families on top, about half the surface each
    import cv2

    weave = cv2.imread(str(job / "pictures" / "weave.png"))[..., ::-1].astype(float)
    orange = (weave[..., 0] > weave[..., 2] + 30).sum()
    blue = (weave[..., 2] > weave[..., 0] + 30).sum()
    assert orange > 2000 and blue > 2000 and 0.5 < orange / blue < 2.0, (orange, blue)
    surface = (weave.min(axis=2) < 235).sum()  # the background is white
    assert orange + blue > 0.8 * surface, "the strips cover the surface in the preview"
    # the foliation really is of the scanned object: a torus closed by the mesher
    report = json.loads((job / "foliate" / "report.json").read_text())
    assert report["topology"]["genus"] == 1
    # status and jobs agree with the summary
    assert main(["status", "small", "--jobs", str(out), "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["state"] == "done" and status["fault"] is None and status["owner_pid"] is None
    assert [s["status"] for s in status["stages"]] == ["done"] * 6
    assert status["history"][0] == {**status["history"][0], "from": "idle", "to": "calibrating"}
    assert status["history"][-1]["to"] == "done"
    assert main(["jobs", "--jobs", str(out), "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    assert [j["job"] for j in listing["jobs"]] == ["small"]
    # resuming a finished job redoes nothing
    assert main(["resume", "small", "--jobs", str(out), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert {s["this_run"] for s in again["stages"]} == {"skipped"}
    # the thorough nesting, asked for on resume, re-runs the layout (and so the cut) only
    assert main(["resume", "small", "--jobs", str(out), "--json", "--nest", "thorough",
                 "--nest-seconds", "1"]) == 0
    thorough = json.loads(capsys.readouterr().out)
    assert [s["stage"] for s in thorough["stages"] if s["this_run"] == "ran"] == ["layout", "cut"]
    layout = json.loads((job / "sheets" / "layout.json").read_text())
    assert "sparrow" in layout["nestings_tried"] and layout["nesting"] in layout["nestings_tried"]


def test_bad_input_is_a_clear_error(tmp_path, capsys):
    assert main(["run", "--object", str(tmp_path / "missing.ply"), "--sim", "--jobs", str(tmp_path)]) == 3
    err = capsys.readouterr().err
    assert "object mesh not found" in err and "Traceback" not in err
    assert main(["status", "nope", "--jobs", str(tmp_path)]) == 3
    assert "no job 'nope'" in capsys.readouterr().err
    bad = tmp_path / "station.toml"
    bad.write_text("[station]\nname = 'x'\n")
    assert main(["jobs", "--config", str(bad)]) == 3
    assert "missing key 'station.jobs'" in capsys.readouterr().err


def test_the_demo_cuts_on_the_station_strip_defaults(tmp_path):
    """The demo keeps its smaller camera and mesh, not strip parameters of its own: its job gets the
    station configuration's strips (12 + 12, 150 mm) and the foliate stage's minimum width."""
    from rig.commands.demo import DEMO
    from rig.config import load_config
    from rig.station import job_params

    assert not {"strips", "strips_v", "width_mm", "size_mm", "min_width_mm", "even_widths"} & set(DEMO)
    mesh = tmp_path / "ring.ply"
    mesh.write_text("ply\n")  # job_params only checks that the object is a file
    config = load_config(None, sim=True)
    demo = job_params(config, object_path=mesh, sim=True, **{k: v for k, v in DEMO.items() if k != "sample"})
    plain = job_params(config, object_path=mesh, sim=True)
    for key in ("strips", "strips_v", "size_mm"):
        assert demo[key] == plain[key], key
    assert (demo["strips"], demo["strips_v"], demo["size_mm"]) == (12, 12, 150.0)
