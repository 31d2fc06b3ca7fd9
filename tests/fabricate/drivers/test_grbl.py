"""One contract suite for the GRBL streamer, run against every backend.

Backends: the emulator over ``socket://``, over a pseudo-terminal (as a USB controller would be)
and over ``rfc2217://`` (a telnet serial server in front of the pseudo-terminal), all through
pyserial, and real hardware when ``--hardware-port URL`` is given. On hardware the
jobs are small relative moves with the laser off (M5 S0) that end where they started.

Checks that need the emulator's inside view (its execution log, RX-buffer overflow counter) run
only there; every emulator test fails if the RX buffer ever overflowed or an EEPROM write lost bytes.
"""
from __future__ import annotations

import dataclasses
import os
import socket
import threading
import time

import pytest
import serial
import serial.rfc2217

from fabricate.drivers.grbl import (RECONNECT_PAUSE_S, ConnectionLost, Grbl, GrblAlarm, GrblJobError, _open_link,
                                    clean_line, parse_status)
from geometry.errors import DeviceError
from sim.grbl_emulator import GrblEmulator
from tests.waiting import wait_for

# pyserial 3.5's rfc2217 client calls Thread.setDaemon/setName
pytestmark = [pytest.mark.filterwarnings("ignore::DeprecationWarning:serial.rfc2217"),
              pytest.mark.usefixtures("nothing_left_running")]


@dataclasses.dataclass
class Backend:
    kind: str
    url: str
    emu: GrblEmulator | None


def _emulator(kind, **kw):
    kw.setdefault("time_scale", 50.0)
    kw.setdefault("settings", {32: 1, 10: 3})
    emu = GrblEmulator(**kw)
    url = emu.start_socket() if kind == "socket" else emu.start_pty()
    return emu, url


class _NoModemLines:
    """A pseudo-terminal has no modem lines (TIOCMGET fails): report them low, ignore setting them."""

    cts = dsr = ri = cd = False

    def __init__(self, port):
        object.__setattr__(self, "_port", port)

    def __getattr__(self, name):
        return getattr(self._port, name)

    def __setattr__(self, name, value):
        if name not in ("dtr", "rts", "break_condition"):
            setattr(self._port, name, value)


class Rfc2217Bridge:
    """An RFC 2217 (telnet serial) server on 127.0.0.1 in front of a serial device, for one client."""

    def __init__(self, device: str):
        self.device = device
        self._listener = socket.socket()
        self._listener.bind(("127.0.0.1", 0))
        self._listener.listen(1)
        self._listener.settimeout(0.05)
        self.url = f"rfc2217://127.0.0.1:{self._listener.getsockname()[1]}"
        self._stop = threading.Event()
        self._conn = self._port = self._manager = None
        self._threads = [threading.Thread(target=self._serve, daemon=True)]
        self._threads[0].start()

    def write(self, data):  # the port manager's telnet replies
        self._conn.sendall(data)

    def _serve(self):
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()
            except socket.timeout:
                continue
            conn.settimeout(0.05)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # no Nagle delay on each "ok"
            self._conn = conn
            self._port = serial.serial_for_url(self.device, baudrate=115200, timeout=0.02)
            self._manager = serial.rfc2217.PortManager(_NoModemLines(self._port), self)
            pump = threading.Thread(target=self._to_client, daemon=True)
            self._threads.append(pump)
            pump.start()
            while not self._stop.is_set():
                try:
                    data = conn.recv(1024)
                except socket.timeout:
                    continue
                except OSError:
                    return
                if not data:
                    return
                self._port.write(b"".join(self._manager.filter(data)))
            return

    def _to_client(self):
        while not self._stop.is_set():
            try:
                data = self._port.read(self._port.in_waiting or 1)
                if data:
                    self._conn.sendall(b"".join(self._manager.escape(data)))
            except (OSError, serial.SerialException):
                return

    def close(self):
        self._stop.set()
        for thread in self._threads:
            thread.join(2)
        for handle in (self._conn, self._listener, self._port):
            if handle is not None:
                handle.close()


@pytest.fixture(params=["socket", "pty", "rfc2217", "hardware"])
def backend(request, hardware_port):
    if request.param == "hardware":
        if not hardware_port:
            pytest.skip("real hardware only with --hardware-port URL")
        yield Backend("hardware", hardware_port, None)
        return
    emu, url = _emulator("pty" if request.param == "rfc2217" else request.param)
    bridge = Rfc2217Bridge(url) if request.param == "rfc2217" else None
    try:
        yield Backend(request.param, bridge.url if bridge else url, emu)
        snap = emu.snapshot()
        assert snap["rx_overflows"] == 0, "the streamer overflowed GRBL's RX buffer"
        assert snap["eeprom_dropped"] == 0, "bytes were sent while GRBL was writing EEPROM"
        assert snap["max_rx_used"] <= 128
    finally:
        if bridge is not None:
            bridge.close()
        emu.close()


@pytest.fixture
def grbl(backend):
    # rfc2217's open purges the input, so its welcome is lost and the soft-reset fallback greets us
    g = Grbl(backend.url, welcome_timeout=0.5 if backend.emu else 3.0)
    g.open()
    try:
        yield g
    finally:
        g.close()


def square_job(cycles: int, feed: float = 3000.0) -> list[tuple[int, str]]:
    """Small relative squares, laser off, each line numbered (N words) so every line is unique.

    Net motion is zero: the job ends where it started.
    """
    lines = ["G21 G91", "M5 S0", f"F{feed:g}"]
    for k in range(cycles):
        a = 0.2 + 0.01 * (k % 7)
        b = 0.3 + 0.01 * (k % 5)
        lines += [f"G1 X{a:.3f}", f"G1 Y{b:.3f}", f"G1 X{-a:.3f}", f"G1 Y{-b:.3f}"]
    lines.append("G90")
    return [(i + 1, clean_line(f"N{i + 1} {text}" if text.startswith("G1 ") else text))
            for i, text in enumerate(lines)]


def test_handshake_reads_buffer_sizes_and_laser_mode(grbl, backend):
    info = grbl.handshake()
    assert info["version"].startswith("1.1")
    assert info["rx_buffer_size"] >= 128 and info["planner_blocks"] >= 15
    assert int(info["settings"][32]) == 1
    if backend.emu:
        assert (info["rx_buffer_size"], info["planner_blocks"]) == (128, 15)


def test_thousands_of_lines_arrive_once_in_order(grbl, backend):
    grbl.handshake()
    job = square_job(500)  # 2004 lines
    sent, acked = [], []
    result = grbl.stream(job, on_sent=sent.append, on_ack=acked.append)
    final = grbl.wait_idle(60)
    numbers = [n for n, _ in job]
    assert sent == numbers and acked == numbers
    assert result["acknowledged"] == len(job)
    start = final.mpos
    if backend.emu:
        executed = [e.text for e in backend.emu.executed_lines()]
        assert executed == [text for _, text in job]  # nothing lost, duplicated or reordered
        # Several lines were in GRBL's buffer at once: the streamer counted characters and ran ahead
        # (send-and-wait never holds more than one line). How full it got beyond that depends on how
        # fast the emulated planner drains, i.e. on the machine's load, so that is not asserted.
        longest = max(len(text) + 1 for _, text in job)
        assert backend.emu.snapshot()["max_rx_used"] > 2 * longest
        assert start == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)


def test_on_sent_comes_before_the_write_and_ack_after(grbl, backend):
    grbl.handshake()
    order = []
    grbl.stream(square_job(5), on_sent=lambda n: order.append(("sent", n)),
                on_ack=lambda n: order.append(("ack", n)))
    for n in range(1, 24):
        assert order.index(("sent", n)) < order.index(("ack", n))
    grbl.wait_idle(30)


def test_error_stops_the_job_with_line_number_and_grbl_message(grbl, backend):
    grbl.handshake()
    job = square_job(3)
    job.insert(6, (99, "G5X1"))  # G5 (cubic spline) is not supported by GRBL 1.1
    with pytest.raises(GrblJobError) as info:
        grbl.stream(job)
    assert info.value.line_no == 99 and info.value.code == 20
    assert "line 99" in str(info.value) and "Unsupported command" in str(info.value)
    grbl.abort()


def test_check_mode_reports_every_bad_line_and_moves_nothing(grbl, backend):
    grbl.handshake()
    job = [(1, "G21G90"), (2, "G1X1"), (3, "F1000"), (4, "G1X2"), (5, "G5X1"), (6, "M5")]
    errors = grbl.check(job)
    assert [(n, code) for n, code, _ in errors] == [(2, 22), (5, 20)]
    assert "Undefined feed rate" in errors[0][2]
    assert grbl.query_status().state == "Idle"  # check mode is off again
    if backend.emu:
        assert backend.emu.executed_lines("motion") == []


def test_status_reports_parse_and_arrive_at_about_5_hz(grbl, backend):
    status = grbl.query_status()
    assert status.state in ("Idle", "Alarm") and status.mpos is not None and len(status.mpos) >= 3
    # The driver asks on its own: time two of its polling periods (from the arrival of one report to
    # the second after it), whatever the phase of its polling when the test looks.
    count = lambda: (grbl._status_count, time.monotonic())
    count0, _ = count()
    first, t_first = wait_for(count, lambda seen: seen[0] > count0, "a status report", 2.0, step=0.002)
    _, t_last = wait_for(count, lambda seen: seen[0] >= first + 2, "two more status reports", 3.0, step=0.002)
    assert 3 <= 2 / (t_last - t_first) <= 8  # reports per second


def test_hold_stops_motion_and_resume_waits_for_hold_complete(grbl, backend):
    grbl.handshake()
    step = 50 if backend.emu else 5  # emulator: 10 s moves at x50; hardware: 1 s moves
    job = [(1, "G21G91"), (2, "M5S0"), (3, "F300")]
    job += [(4 + k, f"G1X{step if k % 2 == 0 else -step}") for k in range(6)]
    done = {}
    thread = threading.Thread(target=lambda: done.update(r=grbl.stream(job)), daemon=True)
    thread.start()
    grbl.wait_status(lambda s: s.state == "Run", 5)
    grbl.feed_hold()
    held = grbl.wait_hold_complete(5)
    assert held.hold_complete
    time.sleep(0.1)  # an observation window: held, nothing may move
    still = grbl.query_status()
    assert still.hold_complete and still.mpos == pytest.approx(held.mpos, abs=1e-3)
    grbl.resume()
    thread.join(30)
    grbl.wait_idle(30)
    if backend.emu:
        names = [e for _, e in backend.emu.events if e in ("hold", "hold complete", "resume")]
        assert names == ["hold", "hold complete", "resume"]
        assert len(backend.emu.executed_lines("motion")) == 6


def test_abort_holds_then_resets_without_losing_position(grbl, backend):
    grbl.handshake()
    step = 50 if backend.emu else 5
    job = [(1, "G21G91"), (2, "M5S0"), (3, "F300")]
    job += [(4 + k, f"G1X{step if k % 2 == 0 else -step}") for k in range(6)]
    thread = threading.Thread(target=lambda: _swallow(grbl.stream, job), daemon=True)
    thread.start()
    grbl.wait_status(lambda s: s.state == "Run", 5)
    grbl.abort()
    thread.join(10)
    status = grbl.query_status()
    assert status.state == "Idle"  # a reset after a completed hold raises no ALARM:3
    assert grbl.alarm is None
    if backend.emu:
        assert backend.emu.snapshot()["planner"] == 0  # the reset flushed the rest of the job
        assert backend.emu._gc["spindle"] == "M5"  # the laser is off after the reset


def _swallow(fn, *args):
    try:
        fn(*args)
    except DeviceError:
        pass


def test_eeprom_writes_go_alone(grbl, backend):
    if backend.kind == "hardware":
        pytest.skip("does not rewrite a real controller's settings")
    grbl.handshake()
    job = [(1, "G21G91"), (2, "F3000")]
    for k in range(30):
        job += [(len(job) + 1, "G1X0.5"), (len(job) + 2, "$110=6000.000"), (len(job) + 3, "G1X-0.5")]
    grbl.stream(job)
    grbl.wait_idle(20)
    assert [e.text for e in backend.emu.executed_lines()] == [t for _, t in job]


# ---------------------------------------------------------------- emulator-only behaviour
def test_a_socket_link_closes_at_once_and_only_a_quick_reconnect_waits():
    """pyserial sleeps 0.3 s in every socket:// close for the sake of a quick reconnect; the driver
    closes at once and makes a reconnect to the same URL wait out the rest of the pause instead."""
    emu, url = _emulator("socket")
    try:
        g = Grbl(url, welcome_timeout=1.0).open()
        t0 = time.monotonic()
        g.close()
        closed = time.monotonic()
        assert closed - t0 < RECONNECT_PAUSE_S  # pyserial's close alone would take 0.3 s
        link = _open_link(url, timeout=0.05)    # straight back to the same server: it waits
        assert time.monotonic() - closed >= RECONNECT_PAUSE_S - 0.01
        link.close()                            # a bare link close is not the driver's: no pause owed
        t1 = time.monotonic()
        link = _open_link(url, timeout=0.05)
        link.close()
        assert time.monotonic() - t1 < RECONNECT_PAUSE_S
    finally:
        emu.close()


@pytest.mark.parametrize("kind", ["socket", "pty"])
def test_refuses_without_laser_mode(kind):
    emu, url = _emulator(kind, settings={32: 0})
    try:
        with Grbl(url, welcome_timeout=1.0) as g:
            with pytest.raises(DeviceError, match=r"\$32"):
                g.handshake()
    finally:
        emu.close()


@pytest.mark.parametrize("kind", ["socket", "pty"])
def test_alarm_stops_the_job_with_grbl_message(kind):
    emu, url = _emulator(kind, time_scale=5.0)
    try:
        with Grbl(url, welcome_timeout=1.0) as g:
            g.handshake()
            # a limit switch trips once 100 lines are in (deterministic, whatever the machine's load)
            trip = lambda n: emu.trigger_alarm(1) if n == 100 else None
            with pytest.raises(GrblAlarm) as info:
                g.stream(square_job(200), on_ack=trip)
            assert info.value.code == 1 and "Hard limit" in str(info.value)
    finally:
        emu.close()


@pytest.mark.parametrize("kind", ["socket", "pty"])
def test_lost_connection_records_last_acknowledged_line(kind):
    emu, url = _emulator(kind, time_scale=5.0)
    try:
        with Grbl(url, welcome_timeout=1.0) as g:
            g.handshake()
            acked = []

            def on_ack(n):
                acked.append(n)
                if n == 200:
                    emu.drop_connection()  # the cable is pulled mid-job

            with pytest.raises(ConnectionLost) as info:
                g.stream(square_job(300), on_ack=on_ack)
            assert acked[-1] >= 200 and info.value.last_acked == acked[-1]
            assert "lost the connection" in str(info.value) and f"line {acked[-1]}" in str(info.value)
    finally:
        emu.close()


def test_buffer_sizes_come_from_the_controller_not_from_constants():
    """A controller with a 1024-byte RX buffer and 100 planner blocks (a 32-bit GRBL port)."""
    emu = GrblEmulator(time_scale=50.0, settings={32: 1}, rx_buffer_size=1024, planner_blocks=100)
    url = emu.start_socket()
    try:
        with Grbl(url, welcome_timeout=0.5) as g:
            info = g.handshake()
            assert (info["rx_buffer_size"], info["planner_blocks"]) == (1024, 100)
            g.stream(square_job(100))
            g.wait_idle(30)
        snap = emu.snapshot()
        assert 512 < snap["max_rx_used"] <= 1024 and snap["rx_overflows"] == 0
    finally:
        emu.close()


def test_port_without_reset_gets_a_soft_reset_for_its_welcome():
    emu, url = _emulator("socket", reset_on_connect=False)
    try:
        with Grbl(url, welcome_timeout=0.3) as g:
            assert g.welcome.startswith("Grbl 1.1")
            assert g.handshake()["rx_buffer_size"] == 128
    finally:
        emu.close()


@pytest.mark.parametrize("mode, latency, starves", [("count", 0.010, False), ("wait", 0.020, True)])
def test_character_counting_keeps_the_planner_fed(mode, latency, starves):
    """Short moves (1 mm at 1200 mm/min: 50 ms each) over a slow serial line, machine time x2."""
    emu, url = _emulator("socket", time_scale=2.0, latency_s=latency)
    try:
        with Grbl(url, welcome_timeout=1.0) as g:
            g.handshake()
            job = [(1, "G21G91"), (2, "M5S0"), (3, "F1200")]
            job += [(4 + k, "G1X1" if (k // 10) % 2 == 0 else "G1X-1") for k in range(60)]
            g.stream(job, mode=mode)
            g.wait_idle(30)
        starvations = emu.snapshot()["starvations"]
        assert (starvations > 0) == starves, starvations
    finally:
        emu.close()


def test_parse_status_fields():
    s = parse_status("<Hold:0|MPos:1.000,-2.500,0.000|Bf:12,100|FS:1500,800|WCO:1.000,1.000,0.000>")
    assert (s.state, s.substate, s.hold_complete) == ("Hold", 0, True)
    assert s.mpos == (1.0, -2.5, 0.0) and s.wpos == (0.0, -3.5, 0.0)
    assert (s.planner_free, s.rx_free, s.feed, s.spindle) == (12, 100, 1500.0, 800.0)
    assert parse_status("<Idle|WPos:1.000,2.000,3.000|F:200>", wco=(1.0, 0.0, 0.0)).mpos == (2.0, 2.0, 3.0)
    assert parse_status("ok") is None
