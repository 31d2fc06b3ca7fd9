"""A GRBL 1.1 controller emulator that speaks the serial protocol, for tests and the demo.

What it reproduces, because the streamer's correctness depends on it:

- a 128-byte serial RX buffer; bytes that arrive when it is full are lost and counted in
  :attr:`GrblEmulator.rx_overflows` (a test fails if that is not zero). Real-time bytes (``?``,
  ``!``, ``~``, 0x18, 0x80-0xFF) are picked off on arrival and never enter the buffer;
- a 15-block planner: a line's bytes leave the RX buffer when the parser reads it, but its ``ok``
  comes only once its motion is queued, so a full planner holds the ``ok`` back;
- motion that takes time: trapezoidal velocity profiles from feed, the axes' maximum rates and
  accelerations (``$110..$122``), GRBL's junction-deviation cornering (``$11``) and a look-ahead
  planner (reverse and forward passes, the last block ending at rest). ``time_scale`` runs machine
  time that many times faster than the wall clock so tests finish quickly. Machine time is the
  controller's, not this thread's: a line counts from the moment its last byte arrived (or the
  line before it was done), a sync or a dwell ends when the machine says, so a busy host that wakes
  the emulator late slows the sender (counted as starvation) but never stretches the motion;
- planner starvation, counted in :attr:`starvations`: a block that finishes with nothing queued
  behind it while more motion follows later (the head stopped because the sender was too slow), or
  a block whose successor arrived only after it had begun slowing down for the end of the queue
  (:attr:`late_arrivals`: the head lost speed for the same reason), or a line that waits for the
  buffer to empty (a laser change) arriving after the head had already stopped; the machine time
  the head stood waiting is :attr:`starved_s`;
- ``ok`` / ``error:N``, ``ALARM:N``, status reports ``<State|MPos:...|Bf:...|FS:...>`` (``$10``),
  feed hold (``Hold:1`` while decelerating, ``Hold:0`` once stopped), resume only from ``Hold:0``,
  soft reset (``ALARM:3`` when it interrupts motion), check mode (``$C``), laser mode (``$32``),
  ``$$``, ``$I``, ``$G``, ``$X``, ``$#``, ``$N``, setting writes;
- EEPROM writes (``$x=``, ``$N=``, ``$I=``, ``$RST=``, ``G10 L2/L20``, ``G28.1``, ``G30.1``) stall
  the controller's serial interrupt for a moment: bytes that arrive meanwhile are lost and counted in
  :attr:`eeprom_dropped` (why senders must send them one at a time);
- a serial line with latency and a byte rate (``latency_s``, ``baud``), both directions;
- a log of every executed line (:attr:`executed`) with wall-clock start and end times, the laser
  state and the path, so tests can check nothing was lost, duplicated, reordered, or run while held.

A feed hold decelerates at the executing block's acceleration along the queued path, crossing into
the next blocks if the stop needs the room (as GRBL does); those blocks start during ``Hold:1``.
Simplifications: one acceleration for the whole stop; no homing, limits, probing, overrides or
jogging.

It is reached at ``socket://127.0.0.1:PORT`` (:meth:`GrblEmulator.start_socket`) or through a
pseudo-terminal (:meth:`GrblEmulator.start_pty`, whose :attr:`url` is the slave device path), so the
code under test goes through pyserial exactly as with a USB controller. Like an Arduino whose DTR line
resets it, the emulator resets and greets each time a client opens the port.
"""
from __future__ import annotations

import dataclasses
import errno
import math
import os
import re
import select
import socket
import threading
import time
import tty
from collections import deque

VERSION = "1.1h"
WELCOME = f"Grbl {VERSION} ['$' for help]"
RX_BUFFER_SIZE = 128
PLANNER_BLOCKS = 15
LINE_BUFFER_SIZE = 80  # GRBL's line buffer: at most 79 characters after spaces and comments are removed

DEFAULT_SETTINGS: dict[int, float] = {
    0: 10, 1: 25, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 1, 11: 0.010, 12: 0.002, 13: 0,
    20: 0, 21: 0, 22: 0, 23: 0, 24: 25.0, 25: 500.0, 26: 250, 27: 1.0,
    30: 1000, 31: 0, 32: 0,
    100: 80.0, 101: 80.0, 102: 250.0,
    110: 6000.0, 111: 6000.0, 112: 500.0,
    120: 1000.0, 121: 1000.0, 122: 10.0,
    130: 400.0, 131: 400.0, 132: 50.0,
}
_INTEGER_SETTINGS = {0, 1, 2, 3, 4, 5, 6, 10, 13, 20, 21, 22, 23, 26, 32}

_RT_STATUS, _RT_HOLD, _RT_RESUME, _RT_RESET = 0x3F, 0x21, 0x7E, 0x18
_EEPROM_STALL_S = 0.015  # how long one EEPROM write keeps the serial interrupt off (wall clock)
_WORD = re.compile(r"([A-Z])([-+]?(?:\d+\.?\d*|\.\d+))?")


@dataclasses.dataclass
class ExecutedLine:
    """One line the controller executed, in execution order.

    ``t_start``/``t_end`` are on the ``time.monotonic()`` scale, read off the machine clock
    (``t0 + machine time / time_scale``: they may lie a little before this thread noticed them); for
    a motion line they are when
    its first block started moving and its last block finished; for other lines the moment the
    parser applied them. ``laser`` is the spindle/laser state the line ran with: (``"M3"``, ``"M4"``
    or ``"M5"``, S value). ``start``/``end`` are machine positions in mm.
    """

    seq: int
    text: str
    kind: str  # "motion", "modal", "dwell", "setting", "system"
    t_start: float | None
    t_end: float | None
    laser: tuple[str, float]
    rapid: bool = False
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    end: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclasses.dataclass
class _Block:
    record: ExecutedLine
    last_of_line: bool
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    length: float
    unit: tuple[float, float, float]
    v_nominal: float  # mm/s
    accel: float  # mm/s^2
    v_junction: float  # the highest speed allowed entering this block
    v_entry: float = 0.0  # planned entry speed
    # execution (machine time)
    t0: float | None = None
    v0: float = 0.0
    v1: float = 0.0
    profile: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # t_acc, t_cruise, t_dec, v_peak
    late: bool = False  # the next block arrived after this one had started its end-of-queue slow-down


def _profile(length, v0, v1, vmax, accel):
    """Trapezoidal profile over ``length`` from ``v0`` to ``v1``: (t_acc, t_cruise, t_dec, v_peak)."""
    if length <= 0.0:
        return 0.0, 0.0, 0.0, v0
    v1 = min(v1, math.sqrt(v0 * v0 + 2.0 * accel * length))
    d_acc = max(vmax * vmax - v0 * v0, 0.0) / (2.0 * accel)
    d_dec = max(vmax * vmax - v1 * v1, 0.0) / (2.0 * accel)
    if d_acc + d_dec <= length:
        return (vmax - v0) / accel, (length - d_acc - d_dec) / vmax, (vmax - v1) / accel, vmax
    v_peak = math.sqrt(max((2.0 * accel * length + v0 * v0 + v1 * v1) / 2.0, max(v0, v1) ** 2))
    return (v_peak - v0) / accel, 0.0, max(v_peak - v1, 0.0) / accel, v_peak


def _distance_at(t, v0, v1, accel, prof):
    """Distance travelled ``t`` seconds into a profile, and the speed then."""
    t_acc, t_cruise, t_dec, v_peak = prof
    if t <= t_acc:
        return v0 * t + 0.5 * accel * t * t, v0 + accel * t
    s = v0 * t_acc + 0.5 * accel * t_acc * t_acc
    t -= t_acc
    if t <= t_cruise:
        return s + v_peak * t, v_peak
    s += v_peak * t_cruise
    t = min(t - t_cruise, t_dec)
    return s + v_peak * t - 0.5 * accel * t * t, max(v_peak - accel * t, v1)


class GrblEmulator:
    """An emulated GRBL 1.1 controller behind a socket or a pseudo-terminal.

    Parameters
    ----------
    time_scale : float
        Machine time runs this many times faster than the wall clock (1 = real time).
    latency_s : float
        One-way serial latency (USB-serial adapters add 1-16 ms), applied in both directions.
    baud : int or None
        Serial byte rate as baud / 10 bytes per second; None for an unlimited line.
    settings : dict, optional
        ``$N`` settings that differ from GRBL's defaults, e.g. ``{32: 1}`` for laser mode.
    reset_on_connect : bool
        Reset and send the welcome line when a client opens the port (an Arduino's DTR reset).
    rx_buffer_size, planner_blocks : int
        GRBL 1.1 on an Uno: 128 and 15 (a 32-bit port such as grblHAL: 1024 and 100).
    """

    def __init__(self, *, time_scale: float = 1.0, latency_s: float = 0.0, baud: int | None = 115200,
                 settings: dict | None = None, reset_on_connect: bool = True,
                 rx_buffer_size: int = RX_BUFFER_SIZE, planner_blocks: int = PLANNER_BLOCKS):
        self.time_scale = float(time_scale)
        self.latency_s = float(latency_s)
        self.byte_rate = None if baud is None else baud / 10.0
        self.reset_on_connect = reset_on_connect
        self.rx_buffer_size = rx_buffer_size
        self.planner_blocks = planner_blocks
        self.settings = dict(DEFAULT_SETTINGS)
        self.settings.update(settings or {})
        self.url: str | None = None
        # counters and logs (read them through the properties)
        self.rx_overflows = 0
        self.eeprom_dropped = 0
        self.starvations = 0  # planner ran empty mid-job, or the next block came too late to keep speed
        self.late_arrivals = 0  # the second kind alone
        self.starved_s = 0.0  # machine seconds spent stopped by starvation
        self.resets = 0
        self.max_rx_used = 0
        self.executed: list[ExecutedLine] = []
        self.events: list[tuple[float, str]] = []  # (wall time, what): "hold", "resume", "reset", ...
        self.received_lines: list[str] = []
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self._listener: socket.socket | None = None
        self._conn: socket.socket | None = None
        self._pty_master: int | None = None
        self._pty_connected = False
        self._drop_requested = False
        self._welcome_due: float | None = None
        self._inbound: deque = deque()
        self._in_free_at = 0.0
        self._outbound = bytearray()
        self._out_queue: deque = deque()
        self._out_free_at = 0.0
        self._power_on()

    # ------------------------------------------------------------------ lifecycle
    def start_socket(self, port: int = 0) -> str:
        """Listen on ``127.0.0.1:port`` (0 picks a free port); return the ``socket://`` URL."""
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", port))
        listener.listen(1)
        listener.setblocking(False)
        self._listener = listener
        self.url = f"socket://127.0.0.1:{listener.getsockname()[1]}"
        self._start_thread()
        return self.url

    def start_pty(self) -> str:
        """Open a pseudo-terminal; return the slave device path to hand to pyserial."""
        master, slave = os.openpty()
        tty.setraw(slave)
        self.url = os.ttyname(slave)
        # Close our slave end: the master then sees POLLHUP until a client opens the device, which is
        # how the emulator notices "port opened" and does its DTR-style reset.
        os.close(slave)
        os.set_blocking(master, False)
        self._pty_master = master
        self._start_thread()
        return self.url

    def _start_thread(self):
        self._thread = threading.Thread(target=self._run, name="grbl-emulator", daemon=True)
        self._thread.start()

    def close(self):
        """Stop the emulator thread and close every socket and file descriptor it holds."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for sock in (self._conn, self._listener):
            if sock is not None:
                try:
                    sock.close()
                except OSError:
                    pass
        self._conn = self._listener = None
        if self._pty_master is not None:
            try:
                os.close(self._pty_master)
            except OSError:
                pass
            self._pty_master = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def drop_connection(self):
        """Cut the line as an unplugged cable would; the controller keeps executing its buffer."""
        with self._lock:
            self._drop_requested = True

    # ------------------------------------------------------------------ test API
    def snapshot(self) -> dict:
        """Counters and state at this instant (a copy)."""
        with self._lock:
            return {
                "state": self._state_name(), "rx_overflows": self.rx_overflows,
                "eeprom_dropped": self.eeprom_dropped, "starvations": self.starvations,
                "starved_s": self.starved_s, "late_arrivals": self.late_arrivals, "resets": self.resets, "max_rx_used": self.max_rx_used,
                "executed": len(self.executed), "planner": len(self._planner), "rx_used": len(self._rx),
                "laser": self._laser_power(),
                "position": tuple(self._machine_position()),
            }

    def executed_lines(self, kind: str | None = None, *, queued: bool = False) -> list[ExecutedLine]:
        """A copy of the execution log: the lines that have started, optionally of one kind only.

        ``queued=True`` adds the lines parsed and queued that have not started yet (``t_start`` None).
        """
        with self._lock:
            return [dataclasses.replace(e) for e in self.executed
                    if (kind is None or e.kind == kind) and (queued or e.t_start is not None)]

    def trigger_alarm(self, code: int = 1):
        """Raise ``ALARM:code`` as a tripped limit switch would: motion stops dead, buffers flushed."""
        with self._lock:
            self._kill_motion()
            self._state = "Alarm"
            self._send(f"ALARM:{code}")
            if code in (1, 2):
                self._send("[MSG:Reset to continue]")
                self._needs_reset = True
            self._event(f"alarm {code}")

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Block until the planner is empty and the machine is at rest (for tests)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if not self._planner and self._pending is None and self._state in ("Idle", "Alarm", "Check"):
                    return True
            time.sleep(0.005)
        return False

    # ------------------------------------------------------------------ controller state
    def _power_on(self):
        self._rx = bytearray()
        # Machine times (s) for the parser's clock, so that the emulator's own scheduling delays
        # (this thread waking late on a busy host) never become machine time: a real GRBL parses a
        # line the moment it has arrived and the line before it is done. ``_eol_arrivals`` holds the
        # arrival time of each line end in ``_rx``; ``_line_at`` is when the line being parsed could
        # be parsed; ``_parser_free_at`` when the parser is done with the line before; ``_idle_since``
        # when the head last came to rest with nothing queued.
        now_m = self._mnow()
        self._eol_arrivals: deque = deque()
        self._line_at = self._parser_free_at = self._idle_since = now_m
        self._planner: list[_Block] = []
        self._pending: dict | None = None
        self._state = "Idle"
        self._hold = None  # None, or dict(t_done=machine time, complete=bool)
        self._check_mode = False
        self._needs_reset = False
        self._pos = [0.0, 0.0, 0.0]  # machine position at the end of the last executed block
        self._gc = {"motion": 0, "absolute": True, "mm": True, "feed": 0.0, "feed_set": False,
                    "spindle": "M5", "s": 0.0, "plane": 17}
        self._gc_pos = [0.0, 0.0, 0.0]  # the parser's position (end of the last queued motion)
        self._status_requested = False
        self._reports = 0
        self._dwell_until: float | None = None
        self._stopped_since: float | None = None  # machine time the planner ran dry under motion
        self._eeprom_busy_until = 0.0

    def _mnow(self) -> float:
        return (time.monotonic() - self._t0) * self.time_scale

    def _wall(self, machine_t: float) -> float:
        return self._t0 + machine_t / self.time_scale

    def _event(self, what: str):
        self.events.append((time.monotonic(), what))

    def _state_name(self) -> str:
        if self._state == "Hold":
            return f"Hold:{0 if self._hold and self._hold['complete'] else 1}"
        return self._state

    # ------------------------------------------------------------------ main loop
    def _run(self):
        while not self._stop.is_set():
            timeout = self._next_wakeup()
            fds = self._poll_fds()
            try:
                if fds:
                    readable, _, _ = select.select(fds, [], [], timeout)
                else:
                    readable = []
                    time.sleep(timeout)
            except (OSError, ValueError):
                readable = []
                time.sleep(0.001)
            with self._lock:
                self._service_transport(readable)
                self._step()

    def _next_wakeup(self) -> float:
        now = time.monotonic()
        wake = now + 0.01
        if self._inbound:
            wake = min(wake, self._inbound[0][0])
        if self._out_queue:
            wake = min(wake, self._out_queue[0][0])
        if self._welcome_due is not None:
            wake = min(wake, self._welcome_due)
        if self._planner and self._planner[0].t0 is not None and self._state == "Run":
            b = self._planner[0]
            wake = min(wake, self._wall(b.t0 + sum(b.profile[:3])))
        if self._hold and not self._hold["complete"]:
            wake = min(wake, self._wall(self._hold["t_done"]))
        return max(0.0, min(wake - now, 0.01))

    def _poll_fds(self):
        fds = []
        if self._listener is not None:
            fds.append(self._listener)
        if self._conn is not None:
            fds.append(self._conn)
        if self._pty_master is not None and self._pty_connected:
            fds.append(self._pty_master)
        return fds

    def _service_transport(self, readable):
        now = time.monotonic()
        if self._drop_requested:
            self._drop_requested = False
            self._disconnect()
        if self._listener is not None and self._listener in readable:
            try:
                conn, _ = self._listener.accept()
            except OSError:
                conn = None
            if conn is not None:
                if self._conn is not None:
                    self._conn.close()
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._conn = conn
                self._on_connect()
        if self._conn is not None and self._conn in readable:
            try:
                data = self._conn.recv(4096)
            except (BlockingIOError, InterruptedError):
                data = None
            except OSError:
                data = b""
            if data == b"":
                # The host closed the port (or died): what it wrote before still arrives and runs,
                # as on a real controller; only replies to nobody are dropped.
                self._conn.close()
                self._conn = None
                self._out_queue.clear()
            elif data:
                self._receive(data, now)
        if self._pty_master is not None:
            self._service_pty(readable, now)
        self._flush_outbound(now)

    def _service_pty(self, readable, now):
        poller = select.poll()
        poller.register(self._pty_master, select.POLLIN)
        events = poller.poll(0)
        hung_up = any(ev & select.POLLHUP for _, ev in events)
        if self._pty_connected and any(ev & select.POLLIN for _, ev in events):
            # read before noticing a hang-up: bytes the host wrote before closing still arrive
            try:
                data = os.read(self._pty_master, 4096)
            except OSError:  # EAGAIN, or EIO once the other side is gone
                data = b""
            if data:
                self._receive(data, now)
                return
        if hung_up and self._pty_connected:
            self._pty_connected = False
            self._out_queue.clear()
        elif not hung_up and not self._pty_connected:
            self._pty_connected = True
            self._on_connect()

    def _disconnect(self):
        """The cable is cut: bytes still on the wire are lost with it."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._pty_master is not None:
            os.close(self._pty_master)
            self._pty_master = None
            self._pty_connected = False
        self._inbound.clear()
        self._out_queue.clear()
        self._event("disconnected")

    def _on_connect(self):
        self._event("connected")
        if self.reset_on_connect:
            # A DTR reset reboots the board: everything is lost, the bootloader waits a moment.
            self._out_queue.clear()
            self._inbound.clear()
            self._reboot()
            self._welcome_due = time.monotonic() + 0.05

    def _receive(self, data: bytes, now: float):
        start = max(now + self.latency_s, self._in_free_at)
        done = start + (len(data) / self.byte_rate if self.byte_rate else 0.0)
        self._in_free_at = done
        self._inbound.append((done, data))

    def _send(self, text: str):
        data = (text + "\r\n").encode("ascii")
        now = time.monotonic()
        # nothing leaves while an EEPROM write has the interrupts off: the "ok" comes after it
        start = max(now + self.latency_s, self._out_free_at, self._eeprom_busy_until)
        done = start + (len(data) / self.byte_rate if self.byte_rate else 0.0)
        self._out_free_at = done
        self._out_queue.append((done, data))

    def _flush_outbound(self, now):
        while self._out_queue and self._out_queue[0][0] <= now:
            self._outbound += self._out_queue.popleft()[1]
        if not self._outbound:
            return
        try:
            if self._conn is not None:
                sent = self._conn.send(self._outbound)
            elif self._pty_master is not None and self._pty_connected:
                sent = os.write(self._pty_master, self._outbound)
            else:
                self._outbound.clear()
                return
            del self._outbound[:sent]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EIO):
                raise
            self._outbound.clear()

    def _step(self):
        now = time.monotonic()
        if self._welcome_due is not None and now >= self._welcome_due:
            self._welcome_due = None
            self._greet()
        while self._inbound and self._inbound[0][0] <= now:
            self._deliver(self._inbound.popleft()[1], now)
        # Lines that arrived while this thread was not running reach the planner first, at the
        # machine time they arrived (see _queue_block); then the machine runs up to now, and what
        # that made ready (a sync, a dwell's end, room in the planner) is parsed.
        if self._welcome_due is None:
            self._parse_available()
        self._advance(self._mnow())
        if self._welcome_due is None:
            self._parse_available()
        if self._status_requested:
            self._status_requested = False
            self._send(self._status_report())

    def _deliver(self, data: bytes, now: float):
        for byte in data:
            if byte == _RT_STATUS:
                self._status_requested = True
            elif byte == _RT_HOLD:
                self._feed_hold()
            elif byte == _RT_RESUME:
                self._cycle_start()
            elif byte == _RT_RESET:
                self._soft_reset(report_alarm=True)
                self._welcome_due = now  # GRBL greets again right after a soft reset
            elif byte >= 0x80:
                pass  # overrides, jog cancel, safety door: accepted and ignored here
            elif now < self._eeprom_busy_until:
                self.eeprom_dropped += 1
            elif len(self._rx) >= self.rx_buffer_size:
                self.rx_overflows += 1
            else:
                self._rx.append(byte)
                self.max_rx_used = max(self.max_rx_used, len(self._rx))
                if byte in (0x0A, 0x0D):
                    self._eol_arrivals.append((now - self._t0) * self.time_scale)

    def _greet(self):
        self._send("")
        self._send(WELCOME)
        if self._state == "Alarm":
            self._send("[MSG:'$H'|'$X' to unlock]")

    # ------------------------------------------------------------------ real-time commands
    def _feed_hold(self):
        self._event("hold")
        if self._state == "Run":
            m = self._mnow()
            self._advance(m)
            block = self._planner[0] if self._planner else None
            if block is None or block.t0 is None:
                self._state, self._hold = "Hold", {"t_done": m, "complete": True}
                return
            s, v = _distance_at(m - block.t0, block.v0, block.v1, block.accel, block.profile)
            # Decelerate at the executing block's acceleration along the queued path; like GRBL the
            # head may cross into the next blocks while it slows down (the planner guarantees it can
            # stop before the end of the queue).
            a = block.accel
            distance = v * v / (2.0 * a)
            queued = sum(b.length for b in self._planner) - s
            if distance > queued:  # cannot happen with a consistent plan; stop at the end of the queue
                distance = queued
                a = v * v / (2.0 * distance) if distance > 1e-12 else a
            t_stop = v / a if v > 1e-9 else 0.0
            self._state = "Hold"
            # base: where the current block starts, measured along the path from the hold point
            self._hold = {"t_done": m + t_stop, "complete": False, "t_h": m, "v_h": v, "decel": a,
                          "distance": distance, "base": -s}
        elif self._state == "Idle":
            self._state, self._hold = "Hold", {"t_done": self._mnow(), "complete": True}

    def _cycle_start(self):
        # GRBL ignores a resume until the hold has completed (Hold:0).
        if self._state == "Hold" and self._hold and self._hold["complete"]:
            self._event("resume")
            self._hold = None
            m = self._mnow()
            if self._planner:
                self._state = "Run"
                self._start_block(self._planner[0], m, 0.0)
                self._replan(m)
            else:
                self._state = "Idle"
                self._idle_since = m

    def _soft_reset(self, *, report_alarm: bool):
        moving = self._state == "Run" or (self._state == "Hold" and self._hold and not self._hold["complete"])
        self.resets += 1
        self._event("reset")
        self._advance(self._mnow())
        pos = self._machine_position()
        alarm = self._state == "Alarm"
        self._kill_motion()
        self._power_on()
        self._pos = list(pos)
        self._gc_pos = list(pos)
        if moving and report_alarm:
            self._send("ALARM:3")  # position may be lost: the machine was stopped dead
        if (moving and report_alarm) or alarm:
            self._state = "Alarm"  # a reset does not clear an alarm; $X (or homing) does

    def _reboot(self):
        """Power-on reset (the DTR line on opening the port): everything is forgotten."""
        self.resets += 1
        self._event("reboot")
        self._kill_motion()
        self._power_on()

    def _kill_motion(self):
        if self._planner and self._planner[0].t0 is not None:
            self._pos = list(self._machine_position())
        for block in self._planner:
            if block.record.t_start is not None and block.record.t_end is None:
                block.record.t_end = time.monotonic()
        self._planner = []
        # Lines parsed but never started (queued blocks, a line waiting for a sync) did not execute:
        # they leave the execution log.
        self.executed = [e for e in self.executed if e.t_start is not None]
        self._pending = None
        self._hold = None
        self._dwell_until = None
        self._rx.clear()
        self._eol_arrivals.clear()
        self._line_at = self._parser_free_at = self._idle_since = self._mnow()

    # ------------------------------------------------------------------ motion
    def _head(self):
        """Distance into the executing block and the speed now: (block, s, v), or None at rest."""
        if not self._planner or self._planner[0].t0 is None:
            return None
        b = self._planner[0]
        m = self._mnow()
        hold = self._hold
        if hold and not hold["complete"]:
            t = min(m, hold["t_done"]) - hold["t_h"]
            v = max(hold["v_h"] - hold["decel"] * t, 0.0)
            return b, min(max(self._hold_distance(m) - hold["base"], 0.0), b.length), v
        if self._state != "Run":
            return None
        s, v = _distance_at(m - b.t0, b.v0, b.v1, b.accel, b.profile)
        return b, min(s, b.length), v

    def _machine_position(self):
        head = self._head()
        if head is None:
            return list(self._pos)
        b, s, _ = head
        return [b.start[i] + b.unit[i] * s for i in range(3)]

    def _laser_power(self) -> float:
        """The laser's output now (S units), as GRBL drives it.

        In laser mode (``$32=1``) the laser is off in a feed hold and during rapids; ``M4`` scales
        the power with the actual speed (off when stopped), ``M3`` holds it constant. Without laser
        mode the spindle simply runs at S while on.
        """
        head = self._head()
        mode, power = head[0].record.laser if head is not None else (self._gc["spindle"], self._gc["s"])
        if mode == "M5":
            return 0.0
        if not self.settings[32]:
            return power
        if self._state == "Hold" or (head is not None and head[0].record.rapid):
            return 0.0
        if mode == "M4":
            return power * head[2] / head[0].v_nominal if head is not None and head[0].v_nominal > 0 else 0.0
        return power

    def _current_speed(self) -> float:
        head = self._head()
        return 0.0 if head is None else head[2]

    def _start_block(self, block: _Block, t0: float, v0: float):
        block.t0, block.v0 = t0, v0
        block.v1 = 0.0
        block.profile = _profile(block.length, v0, 0.0, block.v_nominal, block.accel)
        if block.record.t_start is None:
            block.record.t_start = self._wall(t0)
            block.record.start = tuple(block.start)

    def _hold_distance(self, m: float) -> float:
        """Distance travelled since the feed hold began, at machine time ``m``."""
        hold = self._hold
        t = min(max(m - hold["t_h"], 0.0), hold["t_done"] - hold["t_h"])
        return min(hold["v_h"] * t - 0.5 * hold["decel"] * t * t, hold["distance"])

    def _hold_time_at(self, x: float) -> float:
        """Machine time at which the decelerating head has travelled ``x`` since the hold."""
        hold = self._hold
        v, a = hold["v_h"], hold["decel"]
        return hold["t_h"] + (v - math.sqrt(max(v * v - 2.0 * a * x, 0.0))) / a

    def _advance(self, m: float):
        """Run the machine up to machine time ``m``: finish blocks, complete holds."""
        hold = self._hold
        if hold and not hold["complete"]:
            # blocks the decelerating head runs past before it stops
            while len(self._planner) > 1:
                block = self._planner[0]
                end = hold["base"] + block.length
                if end >= hold["distance"] - 1e-12:
                    break
                t_cross = self._hold_time_at(end)
                if t_cross > m:
                    break
                self._planner.pop(0)
                self._pos = list(block.end)
                if block.last_of_line:
                    block.record.t_end = self._wall(t_cross)
                    block.record.end = tuple(block.end)
                hold["base"] = end
                nxt = self._planner[0]
                nxt.t0 = t_cross  # moving (slowing down), so it counts as started
                if nxt.record.t_start is None:
                    nxt.record.t_start = self._wall(t_cross)
                    nxt.record.start = tuple(nxt.start)
            if m >= hold["t_done"]:
                block = self._planner[0]
                hold["complete"] = True
                # the held block keeps its unfinished part; it restarts from rest on resume
                s_stop = min(max(hold["distance"] - hold["base"], 0.0), block.length)
                stop = [block.start[i] + block.unit[i] * s_stop for i in range(3)]
                block.length = max(block.length - s_stop, 0.0)
                block.start = tuple(stop)
                self._pos = stop
                block.t0 = None
                self._event("hold complete")
        if self._state != "Run":
            return
        while self._planner:
            block = self._planner[0]
            if block.t0 is None:
                self._start_block(block, m, 0.0)
                self._replan(m)
            t_end = block.t0 + sum(block.profile[:3])
            if m < t_end:
                return
            self._planner.pop(0)
            self._pos = list(block.end)
            if block.last_of_line:
                block.record.t_end = self._wall(t_end)
                block.record.end = tuple(block.end)
            if self._planner:
                nxt = self._planner[0]
                self._start_block(nxt, t_end, block.v1)
                self._replan(t_end)
            else:
                self._state = "Idle"
                self._stopped_since = self._idle_since = t_end
                return

    def _replan(self, m: float):
        """GRBL's look-ahead: reverse pass from a stop after the last block, forward pass from now."""
        blocks = self._planner
        if not blocks:
            return
        n = len(blocks)
        executing = blocks[0].t0 is not None and self._state == "Run"
        exit_v = 0.0
        for i in range(n - 1, 0, -1):
            b = blocks[i]
            b.v_entry = min(b.v_junction, math.sqrt(exit_v * exit_v + 2.0 * b.accel * b.length))
            exit_v = b.v_entry
        first = blocks[0]
        v_prev = first.v0 if executing else 0.0
        for i in range(1, n):
            prev = blocks[i - 1]
            reach = math.sqrt(v_prev * v_prev + 2.0 * prev.accel * prev.length)
            blocks[i].v_entry = min(blocks[i].v_entry, reach)
            v_prev = blocks[i].v_entry
        if executing and n > 1:
            want = blocks[1].v_entry
            if want != first.v1:
                new = _profile(first.length, first.v0, want, first.v_nominal, first.accel)
                elapsed = m - first.t0
                old_decel_start = first.profile[0] + first.profile[1]
                new_decel_start = new[0] + new[1]
                # The profile up to now is history: it may change only if it has not started slowing.
                if elapsed <= old_decel_start and elapsed <= new_decel_start:
                    first.v1 = min(want, math.sqrt(first.v0 ** 2 + 2.0 * first.accel * first.length))
                    first.profile = _profile(first.length, first.v0, first.v1, first.v_nominal, first.accel)
                elif want > first.v1 + 1e-6 and n == 2:
                    # The next block came after this one had begun slowing for the end of the queue.
                    first.late = True
            blocks[1].v_entry = min(blocks[1].v_entry, first.v1)

    def _make_block(self, record, last, start, end, feed_mm_min, rapid, prev) -> _Block | None:
        delta = [end[i] - start[i] for i in range(3)]
        length = math.sqrt(sum(d * d for d in delta))
        if length < 1e-9:
            return None
        unit = tuple(d / length for d in delta)
        rates = [self.settings[110], self.settings[111], self.settings[112]]
        accels = [self.settings[120], self.settings[121], self.settings[122]]
        v = float("inf") if rapid else feed_mm_min
        a = float("inf")
        for i in range(3):
            if abs(unit[i]) > 1e-12:
                v = min(v, rates[i] / abs(unit[i]))
                a = min(a, accels[i] / abs(unit[i]))
        v /= 60.0
        v_junction = 0.0
        if prev is not None:
            cos_theta = -sum(prev.unit[i] * unit[i] for i in range(3))
            if cos_theta < -0.999999:
                v_junction = float("inf")
            elif cos_theta < 0.999999:
                sin_half = math.sqrt(0.5 * (1.0 - cos_theta))
                v_junction = math.sqrt(a * self.settings[11] * sin_half / (1.0 - sin_half))
            v_junction = min(v_junction, v, prev.v_nominal)
        return _Block(record, last, tuple(start), tuple(end), length, unit, v, a, v_junction)

    def _queue_block(self, block: _Block):
        # When the block reached the planner on a controller that never lags: once its line could
        # be parsed, not before the head came to rest (from Idle) or began its block (while running),
        # and not after now.
        m = min(self._line_at, self._mnow())
        if self._state == "Run":
            self._advance(m)  # the head as it was when the block arrived
        if self._state == "Idle":
            m = max(m, self._idle_since)
        elif self._planner and self._planner[0].t0 is not None:
            m = max(m, self._planner[0].t0)
        m = min(m, self._mnow())
        if (not self._planner and self._stopped_since is not None and self._state == "Idle"
                and m > self._stopped_since):
            # The head stopped because nothing was queued, and motion goes on: the planner starved.
            self.starvations += 1
            self.starved_s += m - self._stopped_since
        self._stopped_since = None
        self._planner.append(block)
        if self._state == "Idle":
            self._state = "Run"
            self._start_block(block, m, 0.0)
        head = self._planner[0]
        was_late = head.late
        self._replan(m)
        if head.late and not was_late:
            self.starvations += 1
            self.late_arrivals += 1

    # ------------------------------------------------------------------ the line protocol
    def _parse_available(self):
        for _ in range(64):  # bounded work per wake-up
            if self._pending is not None:
                if not self._service_pending():
                    return
                continue
            if self._needs_reset:
                return  # a critical alarm (hard limit) ignores the serial stream until a reset
            eol = -1
            for i, byte in enumerate(self._rx):
                if byte in (0x0A, 0x0D):
                    eol = i
                    break
            if eol < 0:
                return
            raw = bytes(self._rx[:eol]).decode("ascii", "replace")
            del self._rx[:eol + 1]
            arrived = self._eol_arrivals.popleft() if self._eol_arrivals else self._mnow()
            self._line_at = self._parser_free_at = max(arrived, self._parser_free_at)
            # An empty line (also the LF of a CR LF pair) is answered "ok", as GRBL does: why senders
            # end lines with LF alone.
            self.received_lines.append(raw)
            self._execute_line(raw)

    def _service_pending(self) -> bool:
        """Push a parsed line's blocks into the planner as room appears; ``ok`` once all are in."""
        pend = self._pending
        if pend.get("sync"):
            if self._planner or self._state == "Run":
                return False
            # The stop for the sync is the program's; but if the head was already at rest when
            # the line arrived, it stood waiting for the sender: that much is starvation.
            if self._stopped_since is not None and self._line_at > self._stopped_since:
                self.starvations += 1
                self.starved_s += self._line_at - self._stopped_since
            # the line goes on the moment the buffer ran empty (or it arrived, if later), and from
            # then on the head waits for the sender again
            self._line_at = self._parser_free_at = max(self._line_at, self._idle_since)
            self._stopped_since = self._line_at if self._state == "Idle" else None
        if pend.get("dwell") is not None:
            if self._dwell_until is None:
                if self._planner or self._state == "Run":
                    return False
                start = max(self._line_at, self._idle_since)
                self._dwell_until = start + pend["dwell"]
                pend["record"].t_start = self._wall(start)
            if self._mnow() < self._dwell_until:
                return False
            pend["record"].t_end = self._wall(self._dwell_until)
            self._line_at = self._parser_free_at = self._idle_since = self._dwell_until
            self._dwell_until = None
        blocks = pend.get("blocks", [])
        while blocks and len(self._planner) < self.planner_blocks:
            self._queue_block(blocks.pop(0))
        if blocks:
            return False
        if pend.get("dwell") is not None:
            self._stopped_since = None  # a deliberate stop, not starvation
        if pend.get("record") is not None and pend["record"].kind != "motion" and pend["record"].t_start is None:
            pend["record"].t_start = pend["record"].t_end = time.monotonic()
        self._pending = None
        self._send("ok")
        return True

    def _log(self, text, kind, rapid=False) -> ExecutedLine:
        rec = ExecutedLine(len(self.executed), text, kind, None, None,
                           (self._gc["spindle"], self._gc["s"]), rapid)
        self.executed.append(rec)
        return rec

    def _execute_line(self, raw: str):
        line, overflow = _strip_line(raw)
        if overflow:
            self._send("error:11")  # protocol.c: STATUS_OVERFLOW, the line never reaches the parser
            return
        if not line:
            self._send("ok")
            return
        if line.startswith("$"):
            # a '$' command sees the machine as it is now (lines are parsed before the machine is
            # run up to now: see _step)
            self._advance(self._mnow())
            self._system_command(line, raw)
            return
        if self._state == "Alarm":
            self._send("error:9")
            return
        code = self._gcode(line, raw)
        if code:
            self._send(f"error:{code}")

    def _system_command(self, line: str, raw: str):
        self._stopped_since = None  # a '$' command between jobs: the next motion is a new start
        busy = self._state in ("Run", "Hold") or bool(self._planner)
        if line == "$":
            self._send("[HLP:$$ $# $G $I $N $x=val $Nx=line $J=line $SLP $C $X $H ~ ! ? ctrl-x]")
        elif line == "$$":
            for key in sorted(self.settings):
                value = self.settings[key]
                self._send(f"${key}={int(value)}" if key in _INTEGER_SETTINGS else f"${key}={value:.3f}")
        elif line == "$I":
            self._send(f"[VER:{VERSION}.20190825:]")
            self._send(f"[OPT:V,{self.planner_blocks},{self.rx_buffer_size}]")
        elif line == "$G":
            g = self._gc
            self._send(f"[GC:G{g['motion']} G54 G{g['plane']} G{21 if g['mm'] else 20} "
                       f"G{90 if g['absolute'] else 91} G94 M5 M9 T0 F{g['feed']:g} S{g['s']:g}]"
                       .replace("M5", g["spindle"]))
        elif line == "$#":
            for name in ("G54", "G55", "G56", "G57", "G58", "G59", "G28", "G30", "G92"):
                self._send(f"[{name}:0.000,0.000,0.000]")
            self._send("[TLO:0.000]")
            self._send("[PRB:0.000,0.000,0.000:0]")
        elif line == "$N":
            self._send("$N0=")
            self._send("$N1=")
        elif line == "$C":
            if busy:
                self._send("error:8")
                return
            if self._check_mode:
                self._send("[MSG:Disabled]")
                self._send("ok")
                self._soft_reset(report_alarm=False)
                self._welcome_due = time.monotonic()
                return
            self._check_mode = True
            self._state = "Check"
            self._send("[MSG:Enabled]")
        elif line == "$X":
            if self._state == "Alarm":
                self._state = "Idle"
                self._needs_reset = False
                self._send("[MSG:Caution: Unlocked]")
        elif line == "$H":
            self._send("error:5")  # homing is not enabled ($22=0)
            return
        elif re.fullmatch(r"\$\d+=.*", line):
            if busy:
                self._send("error:8")
                return
            key, _, value = line[1:].partition("=")
            key = int(key)
            if key not in self.settings:
                self._send("error:3")
                return
            try:
                number = float(value)
            except ValueError:
                self._send("error:2")
                return
            if number < 0:
                self._send("error:4")
                return
            self.settings[key] = int(number) if key in _INTEGER_SETTINGS else number
            self._eeprom_write()
            rec = self._log(raw.strip(), "setting")
            rec.t_start = rec.t_end = time.monotonic()
        elif re.fullmatch(r"\$N[01]=.*", line) or line.startswith("$I=") or line.startswith("$RST="):
            if busy:
                self._send("error:8")
                return
            self._eeprom_write()
            if line.startswith("$RST="):
                self._send("[MSG:Restoring defaults]")
        elif line in ("$SLP",):
            self._send("[MSG:Sleeping]")
        else:
            self._send("error:3")
            return
        self._send("ok")

    def _eeprom_write(self):
        self._eeprom_busy_until = time.monotonic() + _EEPROM_STALL_S

    def _gcode(self, line: str, raw: str) -> int:
        """Parse one G-code block; queue its motion (or apply it). Return a GRBL error code or 0."""
        words: dict[str, float] = {}
        g_words: list[float] = []
        m_words: list[float] = []
        pos = 0
        while pos < len(line):
            if not line[pos].isalpha():
                return 1
            match = _WORD.match(line, pos)
            if match is None or match.group(2) is None:
                return 2
            letter, value = match.group(1), float(match.group(2))
            pos = match.end()
            if letter == "G":
                g_words.append(value)
            elif letter == "M":
                m_words.append(value)
            elif letter in "FSXYZIJKPNRTL":
                if letter in words:
                    return 25
                words[letter] = value
            else:
                return 20
        g = dict(self._gc)
        motion = None
        dwell = None
        eeprom = False
        for value in g_words:
            if value in (0, 1, 2, 3):
                if motion is not None:
                    return 21
                motion = int(value)
            elif value == 4:
                dwell = words.get("P")
                if dwell is None:
                    return 28
            elif value in (17, 18, 19):
                g["plane"] = int(value)
            elif value in (20, 21):
                g["mm"] = value == 21
            elif value in (90, 91):
                g["absolute"] = value == 90
            elif value in (94, 54, 40, 49, 80):
                pass
            elif value == 10 and words.get("L") in (2, 20):
                eeprom = True
            elif value in (28.1, 30.1):
                eeprom = True
            else:
                return 20
        spindle_change = False
        program_end = False
        for value in m_words:
            if value in (3, 4, 5):
                spindle_change = g["spindle"] != f"M{int(value)}"
                g["spindle"] = f"M{int(value)}"
            elif value in (2, 30):
                program_end = True
            elif value in (0, 1, 7, 8, 9):
                pass
            else:
                return 20
        if "F" in words:
            if words["F"] < 0:
                return 4
            g["feed"], g["feed_set"] = words["F"], words["F"] > 0
        if "S" in words:
            if words["S"] < 0:
                return 4
            g["s"] = words["S"]
        axes = [a for a in "XYZ" if a in words]
        if motion is None and axes and dwell is None and not eeprom:
            motion = g["motion"]
        if motion is not None:
            g["motion"] = motion
        if axes and motion in (1, 2, 3) and not g["feed_set"]:
            return 22
        if motion in (2, 3) and axes and "I" not in words and "J" not in words and "R" not in words:
            return 35
        if eeprom:
            if self._state in ("Run", "Hold") or self._planner:
                return 8
        # the block is valid: commit the parser state
        scale = 1.0 if g["mm"] else 25.4
        start = list(self._gc_pos)
        target = list(start)
        for i, axis in enumerate("XYZ"):
            if axis in words:
                target[i] = words[axis] * scale if g["absolute"] else start[i] + words[axis] * scale
        self._gc = g
        if self._check_mode:
            self._gc_pos = target if axes and motion is not None else start
            self._send("ok")
            return 0
        if program_end:
            self._gc.update({"motion": 1, "absolute": True, "spindle": "M5", "feed_set": self._gc["feed_set"]})
        if eeprom:
            self._eeprom_write()
            rec = self._log(raw.strip(), "setting")
            rec.t_start = rec.t_end = time.monotonic()
            self._send("ok")
            return 0
        if dwell is not None:
            rec = self._log(raw.strip(), "dwell")
            self._pending = {"record": rec, "dwell": dwell, "blocks": []}
            return 0
        if axes and motion is not None:
            rec = self._log(raw.strip(), "motion", rapid=motion == 0)
            rec.start = tuple(start)
            if motion in (2, 3):
                points = self._arc_points(start, target, words, motion, scale)
            else:
                points = [target]
            blocks = []
            prev = start
            prev_block = self._planner[-1] if self._planner else None
            for point in points:
                block = self._make_block(rec, False, prev, point, g["feed"], motion == 0, prev_block)
                if block is not None:
                    blocks.append(block)
                    prev_block = block
                prev = point
            self._gc_pos = target
            rec.end = tuple(target)
            if not blocks:
                rec.t_start = rec.t_end = time.monotonic()
                self._send("ok")
                return 0
            blocks[-1].last_of_line = True
            # GRBL syncs every spindle state change, even in laser mode (gcode.c, spindle_sync)
            self._pending = {"record": rec, "blocks": blocks, "sync": spindle_change}
            self._service_pending()
            return 0
        # modal-only line (S, F, M3/M4/M5, G90...): a spindle state change waits for the buffer to empty
        rec = self._log(raw.strip(), "modal")
        sync = spindle_change or program_end
        self._pending = {"record": rec, "blocks": [], "sync": sync}
        self._service_pending()
        return 0

    def _arc_points(self, start, target, words, motion, scale):
        cx = start[0] + words.get("I", 0.0) * scale
        cy = start[1] + words.get("J", 0.0) * scale
        r = math.hypot(start[0] - cx, start[1] - cy)
        a0 = math.atan2(start[1] - cy, start[0] - cx)
        a1 = math.atan2(target[1] - cy, target[0] - cx)
        sweep = a1 - a0
        if motion == 2 and sweep >= -1e-9:
            sweep -= 2 * math.pi
        if motion == 3 and sweep <= 1e-9:
            sweep += 2 * math.pi
        tol = self.settings[12]
        segments = 1
        if r > tol:
            segments = max(1, int(abs(0.5 * sweep * r) / math.sqrt(tol * (2 * r - tol))))
        points = []
        for k in range(1, segments):
            a = a0 + sweep * k / segments
            z = start[2] + (target[2] - start[2]) * k / segments
            points.append([cx + r * math.cos(a), cy + r * math.sin(a), z])
        points.append(list(target))
        return points

    def _status_report(self) -> str:
        pos = self._machine_position()
        fields = [self._state_name()]
        label = "MPos" if int(self.settings[10]) & 1 else "WPos"
        fields.append(f"{label}:{pos[0]:.3f},{pos[1]:.3f},{pos[2]:.3f}")
        if int(self.settings[10]) & 2:
            fields.append(f"Bf:{self.planner_blocks - len(self._planner)},{self.rx_buffer_size - len(self._rx)}")
        speed = self._current_speed() * 60.0
        fields.append(f"FS:{speed:.0f},{self._laser_power():.0f}")
        if self._reports % (10 if self._state == "Run" else 30) == 0:
            fields.append("WCO:0.000,0.000,0.000")
        self._reports += 1
        return "<" + "|".join(fields) + ">"


def _strip_line(raw: str) -> tuple[str, bool]:
    """GRBL 1.1's pre-parse of one line: what it keeps, and whether the line overflowed.

    This is ``protocol_main_loop`` in grbl/protocol.c (gnea/grbl 1.1), character by character: once
    a comment or an overflow has begun (``line_flags``), everything up to the end of the line is
    thrown away except that a ``)`` ends a ``(`` comment (nested ``(`` are not counted, and a ``(``
    never closed simply runs to the end of the line: no error); otherwise a character ``<= ' '``
    (blanks, tabs, control characters) is thrown away, a ``/`` (block delete, "NOT SUPPORTED") is
    ignored as a character and the block runs, ``(`` starts a comment, ``;`` starts a comment to
    the end of the line, a character that would be the 80th kept one (``char_counter >=
    LINE_BUFFER_SIZE-1``) sets the overflow flag (``error:11`` at the end of the line), ``a``-``z``
    are upper-cased and anything else is kept as it is (``%``, a stray ``)``: ``gc_execute_line``
    then answers ``error:1``, expected a command letter). The line end itself (``\\n`` or ``\\r``)
    is not part of ``raw``; real-time bytes were taken out on arrival (serial.c), see ``_deliver``.
    """
    out = []
    paren = semicolon = overflow = False
    for ch in raw:
        if paren or semicolon or overflow:
            if ch == ")" and paren:
                paren = False
        elif ch <= " " or ch == "/":
            pass
        elif ch == "(":
            paren = True
        elif ch == ";":
            semicolon = True
        elif len(out) >= LINE_BUFFER_SIZE - 1:
            overflow = True
        elif "a" <= ch <= "z":
            out.append(chr(ord(ch) - 32))
        else:
            out.append(ch)
    return "".join(out), overflow
