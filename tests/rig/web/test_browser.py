"""The web console in a real browser: Debian's headless Chromium driven by Playwright.

The server (the app of `rig serve --sim`) runs in a thread of the test with uvicorn; the GRBL and
Modbus station emulators are the test's own, handed to the console as the station's machine, so
the test can watch the laser hold and open the lid. Jobs run in the console's worker processes.
One long test walks what an operator does and takes screenshots on the way: into the test's tmp_path,
or, with ``LEAFWEAVE_SCREENSHOTS=1``, over the README's in docs/screenshots/ (how they are refreshed).
"""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
SCREENSHOTS = Path(__file__).resolve().parents[3] / "docs" / "screenshots"
#: A small run, as tests/rig/test_demo.py's SMALL, scanning with the simulator's true geometry.
SMALL = {"views": 4, "camera_scale": 0.5, "target_vertices": 2000, "strips": 6, "strips_v": 6,
         "sim_calibration": "truth"}
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian's chromium (scripts/setup.sh)")]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(predicate, timeout: float, what: str, step: float = 0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


@pytest.fixture
def station(tmp_path):
    """The emulated machine and a console serving it on a free port: (url, store, grbl, io)."""
    import uvicorn

    from rig.config import load_config
    from rig.jobstore import JobStore
    from rig.web.app import create_app
    from rig.web.console import Console
    from sim.grbl_emulator import GrblEmulator
    from sim.modbus_station import ModbusStationEmulator

    grbl = GrblEmulator(time_scale=50.0, settings={30: 1000, 32: 1, 130: 600.0, 131: 400.0})
    io = ModbusStationEmulator(time_scale=50.0)
    port_url, io_url = grbl.start_socket(), io.start()
    store = JobStore(tmp_path / "jobs")
    console = Console(load_config(None, sim=True), store, sim=True, port=port_url, io=io_url)
    port = _free_port()
    server = uvicorn.Server(uvicorn.Config(create_app(console), host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    _wait(lambda: server.started, 20, "the server to start")
    try:
        yield f"http://127.0.0.1:{port}", store, grbl, io
    finally:
        server.should_exit = True  # the console's close() stops any job still running, safely
        thread.join(60)
        grbl.close()
        io.close()


@pytest.fixture
def browser(tmp_path):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(tmp_path / "chromium-profile"), executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
            viewport={"width": 1100, "height": 760})
        try:
            yield context
        finally:
            context.close()


@pytest.fixture
def screenshots(tmp_path) -> Path:
    """Where the screenshots go: docs/screenshots/ only when asked (``LEAFWEAVE_SCREENSHOTS=1``), so a
    plain run leaves the tracked files alone."""
    if os.environ.get("LEAFWEAVE_SCREENSHOTS") == "1":
        return SCREENSHOTS
    return tmp_path / "screenshots"


def _state(page) -> str:
    return page.get_by_test_id("job-state").inner_text()


def _shot(page, folder: Path, name: str, width: int = 800) -> None:
    """A screenshot for the README, shrunk to ``width`` pixels so the committed PNGs stay small; read
    back from the file to check it was taken."""
    import cv2
    import numpy as np

    image = cv2.imdecode(np.frombuffer(page.screenshot(full_page=True), np.uint8), cv2.IMREAD_COLOR)
    scale = width / image.shape[1]
    small = cv2.resize(image, (width, round(image.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    folder.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(folder / name), small, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    written = cv2.imread(str(folder / name), cv2.IMREAD_COLOR)
    assert written is not None and written.shape == small.shape and written.std() > 0, name  # not blank


def _rig_status_json(store, job_id: str) -> dict:
    out = subprocess.run([sys.executable, "-m", "rig.cli", "status", job_id, "--json", "--jobs", str(store.root)],
                         capture_output=True, text=True, check=True, env=os.environ.copy())
    return json.loads(out.stdout)


def test_an_operator_runs_pauses_frames_and_aborts_from_the_browser(station, browser, screenshots):
    url, store, grbl, io = station
    page = browser.new_page()
    page.goto(url + "/")
    # --- start a small simulated run from the jobs page
    page.fill("#params", json.dumps({**SMALL, "name": "web-1"}))
    page.get_by_test_id("start").click()
    page.wait_for_url("**/jobs/web-1")
    page.evaluate("window.__noReload = 'still the same page'")

    # --- the state moves through the stages without a reload, the pictures appear
    seen = []

    def cutting():
        state = _state(page)
        if not seen or seen[-1] != state:
            seen.append(state)
        return state == "cutting"

    _wait(cutting, 240, "the cut to start", step=0.05)
    assert page.evaluate("window.__noReload") == "still the same page"
    order = ["scanning", "meshing", "foliating", "laying_out", "ready_to_cut", "cutting"]
    observed = [s for s in seen if s in order]
    assert observed == sorted(observed, key=order.index) and {"scanning", "meshing", "cutting"} <= set(observed), seen
    _wait(lambda: page.get_by_test_id("stage-picture").count() >= 4, 20, "the scan and sheet pictures")
    assert page.locator("[data-testid=stage-picture][data-stage=scan]").count() == SMALL["views"]

    # --- pause during the cut: the emulator holds; then resume
    _wait(lambda: (page.get_by_test_id("progress").inner_text().startswith("cut")
                   and not page.get_by_test_id("pause").is_disabled()), 10, "the pause button")
    assert page.get_by_test_id("resume").is_disabled() and page.get_by_test_id("frame").is_disabled()
    page.get_by_test_id("pause").click()
    _wait(lambda: grbl.snapshot()["state"].startswith("Hold"), 10, "the controller to hold")
    _wait(lambda: _state(page) == "paused", 10, "the page to say paused")
    assert store.job("web-1").state.value == "paused"
    assert not io.coil("laser_enable")  # a hold switches laser enable off
    _wait(lambda: "Hold" in page.locator("#laser").inner_text(), 5, "the laser's status on the page")
    _wait(lambda: "laser-enable: off" in page.get_by_test_id("interlocks").inner_text(), 5,
          "the page to show laser enable off")
    _shot(page, screenshots, "job-paused.png")
    second = browser.new_page()  # a second browser sees the same state
    second.goto(url + "/jobs/web-1")
    _wait(lambda: _state(second) == "paused", 5, "the second page to say paused")
    second.close()  # and closing it changes nothing
    _wait(lambda: not page.get_by_test_id("resume").is_disabled(), 5, "the resume button")
    page.get_by_test_id("resume").click()
    _wait(lambda: grbl.snapshot()["state"] == "Run", 10, "the controller to run again")
    _wait(lambda: _state(page) == "cutting", 10, "the page to say cutting")
    _wait(lambda: _state(page) == "done", 120, "the cut to finish")
    assert page.evaluate("window.__noReload") == "still the same page"
    assert _rig_status_json(store, "web-1") == page.request.get(url + "/api/jobs/web-1").json()

    # --- frame the sheet: the outline, traced with the laser off
    before = len(grbl.executed_lines("motion"))
    coil_before = len(io.coil_changes("laser_enable"))
    _wait(lambda: not page.get_by_test_id("frame").is_disabled(), 10, "the frame button")
    page.get_by_test_id("frame").click()
    _wait(lambda: len(grbl.executed_lines("motion")) >= before + 5 and grbl.snapshot()["state"] == "Idle", 30,
          "the frame to be traced")
    frame = grbl.executed_lines("motion")[before:]
    assert all(m.laser[0] == "M5" or m.laser[1] == 0 for m in frame)
    corners = {tuple(round(v, 1) for v in m.end[:2]) for m in frame}
    assert len(corners) == 4  # the four corners of the outline
    assert not any(on for _, on in io.coil_changes("laser_enable")[coil_before:])
    _shot(page, screenshots, "job-done.png")

    # --- open the lid: the page shows it, start is disabled and refused by the server
    page.goto(url + "/")
    io.open_lid()
    _wait(lambda: "OPEN" in page.get_by_test_id("interlock-lid").inner_text(), 5, "the lid shown open")
    assert page.get_by_test_id("start").is_disabled()
    refused = page.evaluate("""async () => { const r = await fetch('/api/jobs', {method: 'POST',
        headers: {'Content-Type': 'application/json'}, body: JSON.stringify({object: 'sample:ring'})});
        return [r.status, (await r.json()).error]; }""")
    assert refused[0] == 423 and "lid open" in refused[1]
    _shot(page, screenshots, "jobs-lid-open.png")
    io.close_lid()
    _wait(lambda: not page.get_by_test_id("start").is_disabled(), 5, "start enabled again")
    assert page.get_by_test_id("job-row").count() == 1

    # --- abort another run during its cut: the store says aborted, the laser is off
    made = page.request.post(url + "/api/jobs", data={"object": "sample:ring", "params": {**SMALL, "name": "web-2"}})
    assert made.status == 201 and made.json() == {"id": "web-2"}
    _wait(lambda: page.get_by_test_id("job-row").count() == 2, 5, "the second job's row")
    _shot(page, screenshots, "jobs.png")
    page.goto(url + "/jobs/web-2")
    _wait(lambda: _state(page) == "cutting", 240, "the second cut to start", step=0.2)
    _wait(lambda: grbl.snapshot()["laser"] > 0, 20, "the laser to burn")
    page.get_by_test_id("abort").click()
    _wait(lambda: _state(page) == "idle", 40, "the page to show the job stopped")
    job = store.job("web-2")
    assert job.state.value == "idle" and job.owner() is None
    assert "abort" in job.history()[-1]["reason"]
    assert grbl.snapshot()["laser"] == 0 and not io.coil("laser_enable")
    assert grbl.snapshot()["resets"] > 0  # the abort's soft reset: GRBL comes back with the laser off (M5)
    assert page.get_by_test_id("abort").is_disabled() and page.get_by_test_id("pause").is_disabled()
    assert sorted(p.name for p in screenshots.glob("*.png")) == ["job-done.png", "job-paused.png", "jobs-lid-open.png",
                                                                 "jobs.png"]
