"""Where an interrupted cut resumes, against hand-worked G-code."""
from __future__ import annotations

import pytest

from rig.cutting_job import drain_wait, line_times, resume_point

PROGRAM = [(1, "G21"), (2, "G90"), (3, "M5"), (4, "G0X10Y0"), (5, "M4S250"), (6, "G1X20Y0F600"),
           (7, "G1X20Y10"), (8, "G1X10Y10"), (9, "G1X10Y0"), (10, "M5"), (11, "G0X50Y50"),
           (12, "M4S250"), (13, "G1X60Y50F600"), (14, "S200"), (15, "G1X60Y60"), (16, "G1X50Y60"),
           (17, "M5")]


def test_after_a_crash_the_in_flight_line_is_resent():
    row = {"last_sent": 15, "last_acked": 13}
    start, why = resume_point(row, PROGRAM, kept_running=True)
    assert start == 15 and "line 15 was in flight" in why and "no line is skipped" in why


def test_nothing_sent_starts_at_the_beginning():
    assert resume_point({"last_sent": 0, "last_acked": 0}, PROGRAM, kept_running=True)[0] == 0


def test_after_a_hold_it_goes_back_past_the_planner_but_not_past_a_laser_change():
    # line 12 (M4) made GRBL empty its planner: everything before it ran
    assert resume_point({"last_sent": 16, "last_acked": 15}, PROGRAM, kept_running=False)[0] == 13
    # a 2-block planner: lines 9 and 8 queued, 7 moving: resume from 7
    assert resume_point({"last_sent": 9, "last_acked": 9}, PROGRAM, kept_running=False, blocks=2)[0] == 7


def test_line_times_and_drain_wait():
    times = line_times(PROGRAM, accel=1000.0)
    # 10 mm at 600 mm/min = 10 mm/s: 1 s cruise plus 0.01 s lost to acceleration and deceleration
    assert abs(times[6] - 1.01) < 1e-9
    assert abs(times[4] - 0.2) < 1e-9  # a 10 mm rapid at 6000 mm/min: a triangle profile, 2 x 0.1 s
    row = {"last_sent": 9, "last_acked": 7, "at": 1000.0}
    wait = drain_wait(row, PROGRAM, now=1000.0)
    assert abs(wait - (times[4] + times[6] + times[7] + times[8] + times[9] + 0.5)) < 1e-9
    assert drain_wait(row, PROGRAM, now=2000.0) == 0.0


# --- a connection killed in the middle of a cut, both ways that matter -------------------------
def _sheet(path, segments: int = 300) -> list[tuple[int, str]]:
    """A laser job of 1 mm moves (``sheets/sheet_01.gcode``); returns its sendable lines."""
    from fabricate.cutting import read_gcode

    lines = ["; test sheet", "G21 G90", "M4 S500", "F1200"]
    x = 0.0
    for k in range(segments):
        x += 1.0 if (k // 20) % 2 == 0 else -1.0
        lines.append(f"G1 X{x:.3f} Y{k // 20:.3f}")
    lines.append("M5")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return read_gcode(path)["lines"]


@pytest.fixture
def cut_rig(tmp_path):
    """A job ready to cut on an emulated controller and station I/O, and the events it streams."""
    from rig.config import load_config
    from rig.jobstore import JobStore
    from sim.grbl_emulator import GrblEmulator
    from sim.modbus_station import ModbusStationEmulator

    controller = GrblEmulator(time_scale=10.0, settings={32: 1})
    station = ModbusStationEmulator(time_scale=20.0)
    controller.start_socket()
    address = station.start()
    store = JobStore(tmp_path / "jobs")
    job = store.create("j", params={})
    lines = _sheet(job.dir / "sheets" / "sheet_01.gcode")
    job.move("ready_to_cut", "sheets on disk")
    job.move("cutting", "cutting the sheets")
    job.stage_started("cut", {})
    params = {"sim": False, "port": controller.url, "io": address, "check": False}
    try:
        yield job, params, load_config(), controller, station, lines
    finally:
        controller.close()
        station.close()
        store.close()


def _once_after_line(line: int, action):
    """A listener that calls ``action()`` once, when ``line`` (or a later one) is acknowledged."""
    from fabricate import cut_events as ev

    done = []

    def listen(event):
        if isinstance(event, ev.LineAcked) and event.line >= line and not done:
            done.append(event.line)
            action()

    return listen


def _cut_until_lost(job, params, config, trigger):
    """Run the cut with ``trigger(event)`` listening; return the events once the link is lost."""
    from fabricate.drivers.grbl import ConnectionLost
    from rig.cutting_job import cut_job

    events = []

    def listen(event):
        events.append(event)
        trigger(event)

    with pytest.raises(ConnectionLost):
        cut_job(job, params, config, say=lambda m: None, listeners=[listen])
    return events


def test_connection_lost_while_cutting_resumes_from_the_line_in_flight(cut_rig):
    """The controller goes on moving: it runs what it received, so the cut resumes from the last
    line sent (and only that one may run twice), whatever the error message said."""
    from fabricate import cut_events as ev
    from rig.cutting_job import LINK_NOTE, cut_job

    job, params, config, controller, station, lines = cut_rig
    events = _cut_until_lost(job, params, config, _once_after_line(60, controller.drop_connection))
    lost = [e for e in events if isinstance(e, ev.ConnectionLost)]
    assert len(lost) == 1 and lost[0].may_still_move
    row = job.gcode_progress()[0]
    assert lost[0].last_sent == row["last_sent"] > row["last_acked"] >= 60
    assert job.note(LINK_NOTE)["may_still_move"] is True
    # The failed stage's message says nothing of a connection: the resume does not read it.
    job.stage_failed("cut", "the stage failed")
    resumed = []
    summary = cut_job(job, params, config, say=lambda m: None, listeners=[resumed.append])
    assert summary["resumed"][0]["line"] == row["last_sent"]
    assert [e.start for e in resumed if isinstance(e, ev.SheetStarted)] == [row["last_sent"]]
    assert job.note(LINK_NOTE) is None and job.gcode_progress()[0]["done"]


def test_connection_lost_while_held_resumes_before_the_planner(cut_rig):
    """The controller stops: held (the emergency stop) when the link went, it never ran its
    buffer, so the cut resumes a planner's worth of lines before the last acknowledged one, even
    though the message says the connection was lost."""
    from fabricate import cut_events as ev
    from rig.cutting_job import LINK_NOTE, PLANNER_BLOCKS, cut_job, resume_point

    job, params, config, controller, station, lines = cut_rig
    estop = _once_after_line(60, station.press_estop)

    def estop_then_drop(event):
        estop(event)
        if isinstance(event, ev.Held):
            controller.drop_connection()

    events = _cut_until_lost(job, params, config, estop_then_drop)
    assert [type(e) for e in events if isinstance(e, (ev.Held, ev.ConnectionLost))] == [ev.Held, ev.ConnectionLost]
    lost = events[-1]
    assert not lost.may_still_move and job.state.value == "paused"
    row = job.gcode_progress()[0]
    expected, _ = resume_point(row, lines, kept_running=False)
    assert expected <= row["last_acked"] - PLANNER_BLOCKS < row["last_sent"]
    job.stage_failed("cut", "lost the connection to the controller")  # what older code looked for
    assert job.note(LINK_NOTE)["may_still_move"] is False
    station.release_estop()
    job.move("cutting", "resumed")
    summary = cut_job(job, params, config, say=lambda m: None)
    assert summary["resumed"][0]["line"] == expected
    assert job.gcode_progress()[0]["done"]
