"""The interlocked cut (fabricate/cutting.py), against the GRBL and Modbus station emulators.

Everything runs on loopback through the real transports (pyserial to the GRBL emulator, pymodbus
TCP to the station emulator). Times are wall-clock ``time.monotonic()`` on both emulators.
"""
from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from fabricate import cut_events as ev
from fabricate.cutting import JobControl, cut_files, resume_preamble, sigint_pauses
from fabricate.drivers.grbl import ConnectionLost
from geometry.errors import InputError, SafetyStop
from sim.modbus_station import ModbusStationEmulator
from tests.waiting import wait_until
from sim.grbl_emulator import GrblEmulator


pytestmark = pytest.mark.usefixtures("nothing_left_running")  # see tests/conftest.py


@pytest.fixture
def controller():
    emu = GrblEmulator(time_scale=5.0, settings={32: 1})
    emu.start_socket()
    try:
        yield emu
        assert emu.snapshot()["rx_overflows"] == 0
    finally:
        emu.close()


def write_job(path, segments: int, *, feed: float = 1200.0) -> list[str]:
    """A laser job of 1 mm moves along a zigzag; returns the lines as written."""
    lines = ["; test job", f"; estimated_s: {segments * 60.0 / feed:.1f}", "G21 G90", "M4 S500", f"F{feed:g}"]
    x = y = 0.0
    for k in range(segments):
        if (k // 20) % 2 == 0:
            x += 1.0
        else:
            y += 1.0 if k % 2 else 0.0
            x -= 1.0
        lines.append(f"G1 X{x:.3f} Y{y:.3f}")
    lines.append("M5")
    path.write_text("\n".join(lines) + "\n")
    return lines


def sent_lines(lines):
    from fabricate.drivers.grbl import clean_line
    return [clean_line(t) for t in lines if clean_line(t)]


# ---------------------------------------------------------------- the interlocked cut
def _run_in_thread(fn, **kwargs):
    out = {}

    def target():
        try:
            out["result"] = fn(**kwargs)
        except BaseException as exc:  # handed to the test
            out["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread, out


def test_lid_opened_mid_job_holds_and_resumes_losing_nothing(tmp_path, controller, station):
    lines = write_job(tmp_path / "sheet_01.gcode", 240)
    control = JobControl()
    acked, events = [], []
    thread, out = _run_in_thread(cut_files, gcode_paths=[tmp_path / "sheet_01.gcode"], port=controller.url,
                                 io=station.address, control=control, on_ack=acked.append,
                                 listeners=[events.append])
    assert wait_until(lambda: len(controller.executed_lines("motion")) > 30, 10)
    assert station.coil("air_assist") and station.coil("exhaust") and station.coil("laser_enable")
    t_open = time.monotonic()
    station.open_lid()
    assert wait_until(lambda: any(e == "hold" and t >= t_open for t, e in controller.events), 1.0)
    # how fast (at most 100 ms to the hold and to the laser off) is measured by bench/interlock.py
    t_hold = next(t for t, e in controller.events if e == "hold" and t >= t_open)
    laser_off = lambda: [t for t, v in station.coil_changes("laser_enable", t_open) if not v]
    assert wait_until(lambda: laser_off(), 1.0)
    # the head has stopped (Hold:0): GRBL itself would now take a resume, so only the cutter can refuse one
    assert wait_until(lambda: controller.snapshot()["state"] == "Hold:0", 5.0)
    control.resume()  # the operator presses resume with the lid still open: refused
    assert wait_until(lambda: any(isinstance(e, ev.ResumeRefused) for e in events), 2.0)
    assert [e.reason for e in events if isinstance(e, ev.ResumeRefused)] == ["lid open"]
    assert not any(e == "resume" and t >= t_open for t, e in controller.events)
    t_close = time.monotonic()
    station.close_lid()
    # an observation window, counted in the interlock watcher's readings (it alone asks the station
    # now): four requests, so at least two readings of the closed lid and the cutter's ticks after them
    n_requests = station.requests
    assert wait_until(lambda: station.requests >= n_requests + 4, 5.0)
    assert not any(e == "resume" and t >= t_open for t, e in controller.events)  # closing alone is not enough
    control.resume()
    thread.join(30)
    assert "error" not in out, out.get("error")
    t_resume = next(t for t, e in controller.events if e == "resume")
    t_stopped = next(t for t, e in controller.events if e == "hold complete" and t >= t_hold)
    assert t_resume >= t_close
    # no line began executing once the head had stopped, until the resume (while it slowed down it
    # may run into the next queued segment, as GRBL does)
    started_while_held = [e for e in controller.executed_lines("motion") if t_stopped < e.t_start < t_resume]
    assert started_while_held == []
    assert [e.text for e in controller.executed_lines()] == sent_lines(lines)
    assert out["result"]["interlock_trips"] == [{"reason": "lid open"}]
    assert acked == [n for n, t in enumerate(lines, 1) if sent_lines([t])]
    assert station.coils == {"laser_enable": False, "air_assist": False, "exhaust": False}


def test_air_assist_and_exhaust_bracket_the_cut(tmp_path, controller, station):
    write_job(tmp_path / "a.gcode", 20)
    t0 = time.monotonic()
    result = cut_files([tmp_path / "a.gcode"], port=controller.url, io=station.address)
    motion = controller.executed_lines("motion")
    for name in ("air_assist", "exhaust", "laser_enable"):
        changes = station.coil_changes(name, t0)
        on = [t for t, v in changes if v]
        off = [t for t, v in changes if not v]
        assert on and on[0] < motion[0].t_start, name
        assert off and off[-1] >= motion[-1].t_end, name
    assert result["sheets"][0]["acknowledged"] == 24  # 3 set-up lines, 20 moves, M5
    assert result["sheets"][0]["estimated_s"] == pytest.approx(1.0)


def test_estop_mid_job_holds_and_operator_can_abort(tmp_path, controller, station):
    write_job(tmp_path / "a.gcode", 300)
    control = JobControl()
    thread, out = _run_in_thread(cut_files, gcode_paths=[tmp_path / "a.gcode"], port=controller.url,
                                 io=station.address, control=control)
    assert wait_until(lambda: len(controller.executed_lines("motion")) > 20, 10)
    station.press_estop()
    assert wait_until(lambda: controller.snapshot()["state"] == "Hold:0", 2.0)
    control.abort()
    thread.join(15)
    assert isinstance(out.get("error"), SafetyStop) and "aborted" in str(out["error"])
    assert "--start" in str(out["error"])
    assert controller.snapshot()["state"] == "Idle"  # reset after the hold completed: no ALARM:3
    assert not station.coil("laser_enable")


def test_disconnect_mid_job_faults_with_last_acknowledged_line(tmp_path, controller, station):
    write_job(tmp_path / "a.gcode", 400)
    acked = []
    thread, out = _run_in_thread(cut_files, gcode_paths=[tmp_path / "a.gcode"], port=controller.url,
                                 io=station.address, on_ack=acked.append)
    assert wait_until(lambda: len(acked) > 50, 10)
    controller.drop_connection()
    thread.join(15)
    error = out.get("error")
    assert isinstance(error, ConnectionLost), error
    assert error.last_acked["line"] == acked[-1] and error.path.endswith("a.gcode")
    assert "lost the connection" in str(error) and f"line {acked[-1]}" in str(error)
    assert not station.coil("laser_enable")


def test_resume_from_a_line_travels_with_the_laser_off(tmp_path, controller):
    lines = write_job(tmp_path / "a.gcode", 60)
    start = 40  # file line 40 is the 35th move: G1 from the end point of file line 39
    x, y = (float(v[1:]) for v in lines[start - 2].split()[1:])
    cut_files([tmp_path / "a.gcode"], port=controller.url, start=start)
    executed = controller.executed_lines()
    assert [e.text for e in executed[:3]] == ["M5", "G21G90", f"G0X{x:.3f}Y{y:.3f}"]
    assert executed[2].laser[0] == "M5" and executed[2].rapid
    assert executed[2].end == pytest.approx((x, y, 0.0))
    restored = [e.text for e in executed[3:5]]
    assert restored == ["F1200S500", "M4"]
    assert [e.text for e in executed[5:]] == sent_lines(lines[start - 1:])
    assert resume_preamble([(1, "G20G91"), (2, "G1X1F10"), (3, "G1X1")], 3)[2] == "G0X25.400Y0.000"


def test_check_mode_stops_a_bad_job_before_cutting(tmp_path, controller, station):
    lines = write_job(tmp_path / "a.gcode", 10)
    lines.insert(8, "G5 X1")
    (tmp_path / "a.gcode").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="line 9"):
        cut_files([tmp_path / "a.gcode"], port=controller.url, io=station.address, check=True)
    assert controller.executed_lines("motion") == []
    assert not station.coil("laser_enable")


def test_bad_gcode_files_are_input_errors(tmp_path, controller):
    long = tmp_path / "long.gcode"
    long.write_text("G1 X" + "1" * 90 + "\n")
    with pytest.raises(InputError, match="at most 80"):
        cut_files([long], port=controller.url)
    with pytest.raises(InputError, match="not found"):
        cut_files([tmp_path / "missing.gcode"], port=controller.url)


def test_first_ctrl_c_pauses_second_aborts(tmp_path, controller):
    write_job(tmp_path / "a.gcode", 300)
    control = JobControl()
    events = []

    def interrupt_twice():
        wait_until(lambda: len(controller.executed_lines("motion")) > 20, 10)
        os.kill(os.getpid(), signal.SIGINT)
        # the first paused: the cutter says so, and the head has stopped
        wait_until(lambda: any(isinstance(e, ev.Held) for e in events), 5.0)
        wait_until(lambda: controller.snapshot()["state"] == "Hold:0", 2.0)
        os.kill(os.getpid(), signal.SIGINT)

    helper = threading.Thread(target=interrupt_twice, daemon=True)
    helper.start()
    with sigint_pauses(control), pytest.raises(SafetyStop, match="aborted"):
        cut_files([tmp_path / "a.gcode"], port=controller.url, control=control, listeners=[events.append])
    helper.join(5)
    stops = [e for e in events if isinstance(e, (ev.Held, ev.Resumed, ev.Aborted))]
    assert [type(e) for e in stops] == [ev.Held, ev.Aborted] and stops[0].reason == "paused by the operator"
    first_hold_done = min(t for t, e in controller.events if e == "hold complete")
    last_reset = max(t for t, e in controller.events if e == "reset")
    assert first_hold_done < last_reset  # paused first; the abort reset only a stopped machine
    assert controller.snapshot()["state"] == "Idle"


# ---------------------------------------------------------------- the console command
def test_rig_cut_sim_streams_a_sheets_folder_and_logs(tmp_path, capsys):
    from rig.cli import main

    sheets = tmp_path / "sheets"
    sheets.mkdir()
    for n in (1, 2):
        write_job(sheets / f"sheet_0{n}.gcode", 30)
    assert main(["cut", str(sheets), "--sim", "--json"]) == 0
    import json
    summary = json.loads(capsys.readouterr().out)
    assert [s["acknowledged"] for s in summary["sheets"]] == [34, 34]
    log = json.loads((sheets / "cut_log.json").read_text())
    assert log["acknowledged"] == 36 and log["sent"] == 36  # the last file line (M5)


def test_rig_cut_without_io_warns_that_no_interlock_is_watched(tmp_path, controller, capsys, monkeypatch):
    from rig.cli import main

    monkeypatch.chdir(tmp_path)  # no ./station.toml here
    monkeypatch.delenv("LEAFWEAVE_CONFIG", raising=False)
    write_job(tmp_path / "a.gcode", 5)
    assert main(["cut", str(tmp_path / "a.gcode"), "--port", controller.url]) == 0
    assert "no interlock is watched" in capsys.readouterr().err
    assert main(["cut", str(tmp_path / "missing.gcode"), "--port", controller.url]) == 3


def test_a_stop_event_aborts_safely_and_an_open_lid_blocks_the_start(tmp_path, controller, station):
    write_job(tmp_path / "a.gcode", 300)
    stop = threading.Event()
    thread, out = _run_in_thread(cut_files, gcode_paths=[tmp_path / "a.gcode"], port=controller.url,
                                 io=station.address, stop=stop)
    assert wait_until(lambda: len(controller.executed_lines("motion")) > 20, 10)
    stop.set()
    thread.join(15)
    assert isinstance(out.get("error"), SafetyStop)
    assert controller.snapshot()["state"] == "Idle" and controller.snapshot()["planner"] == 0
    station.open_lid()
    n = len(controller.executed_lines())
    with pytest.raises(SafetyStop, match="lid open"):
        cut_files([tmp_path / "a.gcode"], port=controller.url, io=station.address)
    assert len(controller.executed_lines()) == n and not station.coil("laser_enable")


def test_a_rejected_line_stops_the_cut_with_its_line_and_file(tmp_path, controller, station):
    lines = write_job(tmp_path / "a.gcode", 200)
    lines.insert(30, "G5 X1")  # file line 31
    (tmp_path / "a.gcode").write_text("\n".join(lines) + "\n")
    from fabricate.drivers.grbl import GrblJobError
    with pytest.raises(GrblJobError) as info:
        cut_files([tmp_path / "a.gcode"], port=controller.url, io=station.address)
    assert info.value.line_no == 31 and info.value.path.endswith("a.gcode")
    assert "Unsupported command" in str(info.value)
    executed = controller.executed_lines("motion")
    assert len(executed) < 200  # stopped: the rest of the file never ran
    assert controller.snapshot()["planner"] == 0 and not station.coil("laser_enable")


def test_losing_the_station_mid_cut_holds_the_job(tmp_path, controller):
    station = ModbusStationEmulator()
    station.start()
    write_job(tmp_path / "a.gcode", 400)
    control = JobControl()
    messages = []
    thread, out = _run_in_thread(cut_files, gcode_paths=[tmp_path / "a.gcode"], port=controller.url,
                                 io=station.address, control=control, progress=lambda f, m: messages.append(m))
    try:
        assert wait_until(lambda: len(controller.executed_lines("motion")) > 20, 10)
        station.close()  # the I/O module loses power
        assert wait_until(lambda: controller.snapshot()["state"] == "Hold:0", 5.0)
        assert wait_until(lambda: any(m.startswith("held: station I/O not answering") for m in messages), 2.0)
        control.resume()  # refused: the interlocks cannot be read
        assert wait_until(lambda: any(m.startswith("cannot resume: station I/O not answering") for m in messages),
                          2.0)
        assert controller.snapshot()["state"] == "Hold:0"
        assert not any(e == "resume" for _, e in controller.events)
    finally:
        control.abort()
        thread.join(20)
        station.close()
    assert isinstance(out.get("error"), SafetyStop)
