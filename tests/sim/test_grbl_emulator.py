"""The GRBL emulator speaks GRBL 1.1's protocol: checked byte by byte over a raw pyserial link.

Expected values come from GRBL's documentation (Interfacing with Grbl, the real-time command and
message references) and from closed-form trapezoid kinematics, not from the emulator's own code.
"""
from __future__ import annotations

import math
import os
import threading
import time
import types

import pytest
import serial
from serial.urlhandler import protocol_socket

from sim.grbl_emulator import GrblEmulator
from tests.fabricate.grbl_lines import GRBL_LINES
from tests.waiting import wait_for, wait_until


pytestmark = pytest.mark.usefixtures("nothing_left_running")  # see tests/conftest.py


@pytest.fixture
def link(request, monkeypatch):
    params = getattr(request, "param", {})
    emu = GrblEmulator(**{"time_scale": 1.0, "settings": {32: 1, 10: 3}, **params})
    url = emu.start_socket()
    ser = serial.serial_for_url(url, baudrate=115200, timeout=0.5)
    try:
        assert read_until(ser, lambda l: l.startswith("Grbl 1.1"))
        yield emu, ser
    finally:
        # pyserial's socket:// close sleeps 0.3 s "in case of quick reconnects" (the only use of `time`
        # in serial/urlhandler/protocol_socket.py); nothing reconnects to an emulator about to close
        monkeypatch.setattr(protocol_socket, "time", types.SimpleNamespace(sleep=lambda seconds: None))
        ser.close()
        emu.close()


def read_lines(ser, seconds):
    """Every line that comes within ``seconds`` (an observation window: for what must not come)."""
    out = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        line = ser.readline().decode().strip()
        if line:
            out.append(line)
    return out


def read_until(ser, predicate, timeout=2.0):
    deadline = time.monotonic() + timeout
    seen = []
    while time.monotonic() < deadline:
        line = ser.readline().decode().strip()
        if line:
            seen.append(line)
            if predicate(line):
                return seen
    return None


def read_answers(ser, n, timeout=2.0):
    """The lines read until ``n`` answers (``ok`` or ``error:N``) have come."""
    answers = []
    return read_until(ser, lambda l: (l == "ok" or l.startswith("error:")) and answers.append(l) is None
                      and len(answers) == n, timeout)


def status(ser, heard=None):
    """Ask for a status report (``?``) and return it; the lines that came before it go to ``heard``."""
    ser.write(b"?")
    lines = read_until(ser, lambda l: l.startswith("<"))
    assert lines, "no status report"
    if heard is not None:
        heard += lines[:-1]
    return lines[-1]


def wait_status(ser, accept, what, timeout=3.0, heard=None):
    """Ask for status reports until one satisfies ``accept(report)``; return it (or fail naming ``what``
    and the last report)."""
    return wait_for(lambda: status(ser, heard), accept, what, timeout, step=0.002)


def test_rx_buffer_holds_128_bytes_and_counts_the_rest_as_overflow(link):
    emu, ser = link
    ser.write(b"G" * 200)
    snap = wait_for(emu.snapshot, lambda s: s["rx_used"] + s["rx_overflows"] >= 200,
                    "all 200 bytes to arrive, kept or counted as overflow")
    assert snap["rx_used"] == 128 and snap["rx_overflows"] == 72
    assert "Bf:15,0" in status(ser)


def test_ok_is_withheld_while_the_15_block_planner_is_full_then_reset_in_motion_alarms(link):
    emu, ser = link
    ser.write(b"G91F60\n" + b"G1X1\n" * 17)  # 92 bytes; each move takes about 1 s
    heard = []
    # No planner block free, and only the 17th line (5 bytes) left in the RX buffer: the 16th has been
    # taken from it and waits in the parser for a block. Every ok sent by then came before this report.
    report = wait_status(ser, lambda r: "Bf:0,123" in r, "the planner full and the 17th line in the RX buffer",
                         heard=heard)
    assert report.startswith("<Run|")
    # 1 for G91F60, 15 for the queued blocks, none yet for the 16th line
    assert heard.count("ok") == 16
    ser.write(b"\x18")
    lines = read_until(ser, lambda l: l.startswith("Grbl"))
    assert "ALARM:3" in lines  # a reset in motion loses position: GRBL says so
    assert read_until(ser, lambda l: l.startswith("[MSG:"))[-1] == "[MSG:'$H'|'$X' to unlock]"
    ser.write(b"G91\n")
    assert read_until(ser, lambda l: l.startswith(("ok", "error")))[-1] == "error:9"
    ser.write(b"$X\n")
    assert read_until(ser, lambda l: l == "ok")[-2] == "[MSG:Caution: Unlocked]"
    assert status(ser).startswith("<Idle|")


@pytest.mark.parametrize("link", [{"time_scale": 4.0, "settings": {32: 1, 120: 10.0, 121: 10.0}}], indirect=True)
def test_resume_is_ignored_until_the_hold_is_complete(link):
    emu, ser = link
    ser.write(b"G91G1X50F600\n")  # 10 mm/s; at 10 mm/s^2 a hold takes 1 s of machine time (0.25 s here)
    wait_status(ser, lambda r: "|FS:600," in r, "the move to cruise at 10 mm/s")
    ser.write(b"!")
    wait_status(ser, lambda r: r.startswith("<Hold:1|"), "the hold to begin (Hold:1: still slowing down)")
    ser.write(b"~")  # too early: the hold is not complete
    assert status(ser).startswith("<Hold:1|")  # asked after the "~": so the "~" came during Hold:1
    held = wait_status(ser, lambda r: not r.startswith("<Hold:1|"), "the hold to complete")
    assert held.startswith("<Hold:0|")  # not Run: the early resume was ignored, not kept for later
    assert "resume" not in [what for _, what in emu.events]
    time.sleep(0.1)  # an observation window: held at Hold:0, nothing may move (0.4 s of machine time)
    mpos = lambda report: report.split("|")[1]
    assert mpos(status(ser)) == mpos(held)  # stopped: nothing moves
    ser.write(b"~")
    assert status(ser).startswith("<Run|")
    ser.write(b"!")
    wait_status(ser, lambda r: r.startswith("<Hold:0|"), "the second hold to complete")
    ser.write(b"\x18")  # a reset once the hold is complete raises no alarm
    lines = read_until(ser, lambda l: l.startswith("Grbl"))
    assert "ALARM:3" not in lines and status(ser).startswith("<Idle|")


@pytest.mark.parametrize("link", [{"time_scale": 10.0, "settings": {32: 1, 120: 100.0, 121: 100.0}}], indirect=True)
def test_a_single_move_takes_its_trapezoid_time(link):
    emu, ser = link
    ser.write(b"G91G1X10F600\n")
    assert read_until(ser, lambda l: l == "ok") and emu.wait_idle(5)
    (move,) = emu.executed_lines("motion")
    # 10 mm/s, 100 mm/s^2: 0.1 s up, 0.1 s down (0.5 mm each), 9 mm at 10 mm/s: 1.1 s machine time
    assert (move.t_end - move.t_start) * 10.0 == pytest.approx(1.1, abs=1e-6)


@pytest.mark.parametrize("link", [{"time_scale": 10.0, "settings": {32: 1, 120: 100.0, 121: 100.0}}], indirect=True)
def test_a_corner_slows_to_the_junction_deviation_speed(link):
    emu, ser = link
    ser.write(b"G91G1X10F6000\nG1Y10\n")
    assert read_answers(ser, 2) == ["ok", "ok"] and emu.wait_idle(5)
    first, second = emu.executed_lines("motion")
    a, delta, length = 100.0, 0.01, 10.0
    sin_half = math.sqrt(0.5)  # a right angle
    v_corner = math.sqrt(a * delta * sin_half / (1.0 - sin_half))
    v_peak = math.sqrt((2 * a * length + v_corner ** 2) / 2)  # 100 mm/s is never reached in 10 mm
    t_block = v_peak / a + (v_peak - v_corner) / a
    assert (first.t_end - first.t_start) * 10.0 == pytest.approx(t_block, rel=1e-6)
    assert (second.t_end - first.t_start) * 10.0 == pytest.approx(2 * t_block, rel=1e-6)


def test_check_mode_parses_without_moving_and_resets_when_left(link):
    emu, ser = link
    ser.write(b"$C\n")
    assert read_until(ser, lambda l: l == "ok")[-2] == "[MSG:Enabled]"
    ser.write(b"G1X5\n")
    assert read_until(ser, lambda l: l.startswith("error"))[-1] == "error:22"
    ser.write(b"G1X5F100\n")
    assert read_until(ser, lambda l: l == "ok")
    assert status(ser).startswith("<Check|")
    ser.write(b"$C\n")
    lines = read_until(ser, lambda l: l.startswith("Grbl"))
    assert lines[:2] == ["[MSG:Disabled]", "ok"]
    assert emu.executed_lines("motion") == []


def test_errors_for_bad_lines(link):
    emu, ser = link
    for line, code in [(b"G5X1", 20), (b"X", 2), (b"1X2", 1), (b"G0X1X2", 25), (b"G1X" + b"1" * 80, 11),
                       (b"$99=1", 3), (b"G0G1X1", 21)]:
        ser.write(line + b"\n")
        assert read_until(ser, lambda l: l.startswith(("ok", "error")))[-1] == f"error:{code}", line
    ser.write(b"\n(only a comment)\n")
    assert read_answers(ser, 2) == ["ok", "ok"]


def test_lines_are_read_as_grbl_1_1_reads_them(link):
    """Every comment form, an unclosed "(", "/", blanks inside numbers, lower case, the 79-character
    line buffer: the answers GRBL's own source gives (tests/fabricate/grbl_lines.py), and for the
    number rows the feed the parser then holds ($G)."""
    emu, ser = link
    for raw, kept, answer, feed in GRBL_LINES:
        ser.write(raw.encode("ascii") + b"\n")
        assert read_until(ser, lambda l: l.startswith(("ok", "error")))[-1] == answer, raw
        if feed is not None:
            ser.write(b"$G\n")
            gc = read_until(ser, lambda l: l.startswith("[GC:"))
            assert gc and float(gc[-1].split(" F")[1].split()[0]) == feed, (raw, gc)
            assert read_answers(ser, 1)[-1] == "ok"


def test_hard_limit_alarm_ignores_the_stream_until_reset(link):
    emu, ser = link
    emu.trigger_alarm(1)
    assert read_until(ser, lambda l: l == "[MSG:Reset to continue]")[0] == "ALARM:1"
    ser.write(b"G91\n")
    assert read_lines(ser, 0.2) == []  # an observation window: nothing is answered
    ser.write(b"\x18")
    assert read_until(ser, lambda l: l == "[MSG:'$H'|'$X' to unlock]")
    assert status(ser).startswith("<Alarm|")


def test_eeprom_write_loses_bytes_that_arrive_during_it(link):
    emu, ser = link
    ser.write(b"$110=5000\n")
    assert wait_until(lambda: emu.settings[110] == 5000, 1.0, step=0.0005)  # the EEPROM write has begun
    ser.write(b"G91\n")  # arrives while the EEPROM write keeps the serial interrupt off (~15 ms)
    assert read_until(ser, lambda l: l == "ok") == ["ok"]  # the $110's ok, once the write is done
    heard = []
    status(ser, heard)  # asked once that ok came: an answer to G91 would come before the report
    assert heard == []  # the $110 ok only: G91 never arrived
    assert emu.snapshot()["eeprom_dropped"] == 4
    assert emu.settings[110] == 5000


@pytest.mark.parametrize("link", [{"latency_s": 0.02}], indirect=True)
def test_serial_latency_applies_both_ways(link):
    emu, ser = link
    t0 = time.monotonic()
    status(ser)
    assert time.monotonic() - t0 >= 0.04


@pytest.mark.parametrize("link", [{"time_scale": 5.0}], indirect=True)
def test_starvation_is_counted_when_the_sender_is_slow(link):
    emu, ser = link
    ser.write(b"G91F3000\n")
    for k in range(1, 5):
        ser.write(b"G1X1\n")  # 1 mm at 50 mm/s
        # the slow sender: its next line comes only once this move has run and the machine stopped
        wait_for(lambda: (len(emu.executed_lines("motion")), emu.snapshot()["state"], emu.snapshot()["planner"]),
                 lambda seen: seen == (k, "Idle", 0), f"move {k} to run and the machine to stop", 2.0)
    assert emu.snapshot()["starvations"] == 3


def test_opening_the_pty_resets_and_greets_every_time():
    emu = GrblEmulator(settings={32: 1})
    path = emu.start_pty()
    try:
        for _ in range(2):
            with serial.serial_for_url(path, baudrate=115200, timeout=0.5) as ser:
                assert read_until(ser, lambda l: l.startswith("Grbl 1.1h"))
                ser.write(b"$I\n")
                assert "[OPT:V,15,128]" in read_until(ser, lambda l: l == "ok")
            # reopened only once the emulator has seen the port close (its hang-up), as a board sees
            # its USB port close before the next open resets it
            assert wait_until(lambda: not emu._pty_connected, 2.0)
        assert emu.snapshot()["resets"] == 2  # each open rebooted it
    finally:
        emu.close()


@pytest.mark.parametrize("link", [{"time_scale": 2.0, "settings": {32: 1, 10: 3, 120: 50.0, 121: 50.0}}], indirect=True)
def test_laser_mode_power_follows_speed_and_is_off_in_a_hold(link):
    emu, ser = link
    ser.write(b"G91F600M4S1000G1X40\n")  # 10 mm/s cruise, 0.2 s to get there at 50 mm/s^2
    wait_status(ser, lambda r: "|FS:600," in r, "the move to reach 600 mm/min")
    cruising = status(ser)  # a later report: at full speed, not in the last instant of the ramp
    fields = dict(f.split(":") for f in cruising[1:-1].split("|")[1:])
    feed, power = (float(v) for v in fields["FS"].split(","))
    assert feed == pytest.approx(600.0) and power == pytest.approx(1000.0)  # M4 at full speed: full power
    ser.write(b"!")
    report = wait_status(ser, lambda r: not r.startswith(("<Run|", "<Hold:1|")), "the hold to complete")
    assert report.startswith("<Hold:0|") and "|FS:0,0" in report  # stopped: laser off
    assert emu.snapshot()["laser"] == 0.0


@pytest.mark.parametrize("transport", ["socket", "pty"])
def test_lines_written_before_the_host_goes_away_still_run(transport):
    """A host that dies (or closes the port) right after writing: the controller runs what it got."""
    emu = GrblEmulator(time_scale=20.0, settings={32: 1})
    url = emu.start_socket() if transport == "socket" else emu.start_pty()
    try:
        ser = serial.serial_for_url(url, baudrate=115200, timeout=0.5)
        assert read_until(ser, lambda l: l.startswith("Grbl"))
        job = [b"G91F3000", b"M4S100"] + [b"G1X%d" % (k % 3 + 1) for k in range(10)] + [b"M5"]
        ser.write(b"".join(line + b"\n" for line in job))
        ser.close()  # at once: nothing was answered yet
        assert wait_until(lambda: len(emu.executed_lines()) == len(job) and emu.snapshot()["state"] == "Idle", 5)
        assert [e.text.encode() for e in emu.executed_lines()] == job
    finally:
        emu.close()


def test_a_reset_drops_lines_that_never_started_from_the_log(link):
    emu, ser = link
    ser.write(b"G91F60\n" + b"G1X1\n" * 5 + b"M4S100\n")  # 1 mm/s: one move starts; M4 waits (sync)
    wait_for(lambda: (len(emu.received_lines), emu.snapshot()["state"]), lambda seen: seen == (7, "Run"),
             "all 7 lines received (M4 waiting for the moves) and the first move running")
    ser.write(b"\x18")
    assert read_until(ser, lambda l: l.startswith("Grbl"))
    assert [e.text for e in emu.executed_lines()] == ["G91F60", "G1X1"]


@pytest.mark.parametrize("link", [{"time_scale": 1.0, "settings": {32: 1, 10: 3, 120: 200.0, 121: 200.0}}],
                         indirect=True)
def test_a_hold_at_speed_stops_after_v2_over_2a_running_into_the_next_blocks(link):
    emu, ser = link
    ser.write(b"G91\nG1X1F3000\n" + b"G1X1\n" * 22)  # 23 collinear 1 mm blocks, 124 bytes
    assert wait_until(lambda: len(emu.executed_lines("motion")) >= 8, 2)
    ser.write(b"!")
    assert wait_until(lambda: emu.snapshot()["state"] == "Hold:0", 2)
    t_first = emu.executed_lines("motion")[0].t_start
    t_hold = next(t for t, e in emu.events if e == "hold")
    a, v = 200.0, 50.0  # 50 mm/s is reached after v^2 / 2a = 6.25 mm
    t = t_hold - t_first
    x_hold = 0.5 * a * t * t if t < v / a else v * v / (2 * a) + v * (t - v / a)
    assert x_hold > 6.25  # cruising when the hold came
    x_stop = emu.snapshot()["position"][0]
    assert x_stop == pytest.approx(x_hold + v * v / (2 * a), abs=0.05)
    crossed = [e for e in emu.executed_lines("motion") if e.t_start > t_hold]
    assert len(crossed) >= 5  # the stop ran on through blocks queued after the one executing
    ser.write(b"~")
    assert emu.wait_idle(3) or wait_until(lambda: emu.snapshot()["state"] == "Idle", 3)
    assert emu.snapshot()["position"][0] == pytest.approx(23.0, abs=1e-6)
