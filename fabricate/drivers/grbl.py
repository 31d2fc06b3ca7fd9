"""Stream G-code to a GRBL 1.1 controller over pyserial.

The driver is handed its transport as a pyserial URL (:func:`serial.serial_for_url`): a device path
(``/dev/ttyUSB0``), ``socket://host:port`` for networked controllers, ``rfc2217://host:port``.

Protocol, after GRBL's "Interfacing with Grbl" notes:

- Opening a USB port may reset the controller (DTR): :meth:`Grbl.open` waits for the welcome line
  ``Grbl 1.1h ['$' for help]`` and, when none comes (a port that does not reset), sends a soft reset
  to get one. Position is never assumed to survive.
- :meth:`Grbl.handshake` reads ``$I`` (``[OPT:...,blocks,rx_bytes]`` gives the RX buffer size and the
  planner depth), ``$$`` (settings), refuses to cut unless laser mode ``$32=1`` is on, and reports an
  alarm state.
- :meth:`Grbl.stream` uses character counting: the bytes of lines sent but not yet answered (each
  with its newline) never exceed the RX buffer, and only ``ok`` / ``error:N`` free space (status and
  message lines do not). EEPROM-writing lines go one at a time, with nothing else in flight.
- Real-time bytes bypass the buffer: ``?`` status (polled at about 5 Hz and parsed into
  :class:`GrblStatus`), ``!`` feed hold, ``~`` resume (sent only once the hold is complete,
  ``Hold:0``), 0x18 soft reset.
- An ``error:N`` or ``ALARM:N`` stops the job with the file's line number and GRBL's own message for
  the code (:mod:`fabricate.drivers.grbl_codes`); a lost connection raises :class:`ConnectionLost`
  carrying the last acknowledged line.
"""
from __future__ import annotations

import dataclasses
import logging
import queue
import re
import socket
import threading
import time
from collections import deque
from typing import Callable, Iterable

import serial
from serial.urlhandler import protocol_socket

from geometry.errors import DeviceError, SafetyStop

from ..gcode_reader import sendable
from .grbl_codes import alarm_message, error_message

log = logging.getLogger(__name__)

RT_STATUS = b"?"
RT_HOLD = b"!"
RT_RESUME = b"~"
RT_RESET = b"\x18"

_EEPROM_LINE = re.compile(r"^(\$\d+=|\$N\d=|\$I=|\$RST=|G10L(2|20)(?!\d)|G28\.1|G30\.1)")
_WELCOME = re.compile(r"^Grbl\s+(\S+)")
_ERROR = re.compile(r"^error:(\d+)$")
_ALARM = re.compile(r"^ALARM:(\d+)$")
_SETTING = re.compile(r"^\$(\d+)=([-+0-9.]+)")


def clean_line(text: str) -> str:
    """A G-code line as it is sent: what GRBL 1.1 keeps of it ('' if nothing is left).

    :func:`fabricate.gcode_reader.sendable`, so that the driver, the job reader, the checker and the
    resume logic strip lines one way, GRBL's (protocol.c): comments, blanks and ``/`` left out, upper
    case. GRBL ignores them anyway, but they would take room in its 128-byte RX buffer.
    """
    return sendable(text)


def is_eeprom_write(line: str) -> bool:
    """True for lines that make GRBL write EEPROM (settings, offsets, startup lines): send them alone."""
    return bool(_EEPROM_LINE.match(line))


@dataclasses.dataclass(frozen=True)
class GrblStatus:
    """A parsed real-time status report ``<Run|MPos:...|Bf:...|FS:...>``.

    ``state`` is ``Idle``, ``Run``, ``Hold``, ``Jog``, ``Alarm``, ``Door``, ``Check``, ``Home`` or
    ``Sleep``; ``substate`` the number after the colon (``Hold:0`` = hold complete). Positions are
    in mm (``None`` when the report did not carry them); ``planner_free`` and ``rx_free`` are the
    free planner blocks and RX bytes (``Bf:``, when ``$10`` enables it); ``feed`` in mm/min.
    """

    state: str
    substate: int | None = None
    mpos: tuple[float, ...] | None = None
    wpos: tuple[float, ...] | None = None
    planner_free: int | None = None
    rx_free: int | None = None
    feed: float | None = None
    spindle: float | None = None
    line_number: int | None = None
    raw: str = ""
    time: float = 0.0

    @property
    def hold_complete(self) -> bool:
        return self.state == "Hold" and self.substate == 0


def parse_status(text: str, wco: tuple[float, ...] | None = None) -> GrblStatus | None:
    """Parse a status report line; None if ``text`` is not one.

    ``wco`` (the last work coordinate offset seen) lets a report carrying only ``WPos`` or
    ``MPos`` give both.
    """
    text = text.strip()
    if not (text.startswith("<") and text.endswith(">")):
        return None
    fields = text[1:-1].split("|")
    state, _, sub = fields[0].partition(":")
    values: dict = {"state": state, "substate": int(sub) if sub.isdigit() else None, "raw": text,
                    "time": time.monotonic()}
    for field in fields[1:]:
        key, _, data = field.partition(":")
        try:
            numbers = tuple(float(v) for v in data.split(",")) if data else ()
        except ValueError:
            continue
        if key == "MPos":
            values["mpos"] = numbers
        elif key == "WPos":
            values["wpos"] = numbers
        elif key == "WCO":
            wco = numbers
        elif key == "Bf" and len(numbers) >= 2:
            values["planner_free"], values["rx_free"] = int(numbers[0]), int(numbers[1])
        elif key == "FS" and len(numbers) >= 2:
            values["feed"], values["spindle"] = numbers[0], numbers[1]
        elif key == "F" and numbers:
            values["feed"] = numbers[0]
        elif key == "Ln" and numbers:
            values["line_number"] = int(numbers[0])
    if wco is not None:
        if "mpos" in values and "wpos" not in values:
            values["wpos"] = tuple(m - o for m, o in zip(values["mpos"], wco))
        elif "wpos" in values and "mpos" not in values:
            values["mpos"] = tuple(w + o for w, o in zip(values["wpos"], wco))
    return GrblStatus(**values)


class GrblJobError(DeviceError):
    """The controller rejected a line (``error:N``): the job was stopped there."""

    def __init__(self, message, *, line_no=None, code=None, path=None, hint=None):
        super().__init__(message, path=path, hint=hint)
        self.line_no, self.code = line_no, code


class GrblAlarm(SafetyStop):
    """The controller raised ``ALARM:N`` (or is in alarm): motion stopped."""

    def __init__(self, message, *, code=None, line_no=None, path=None, hint=None):
        super().__init__(message, path=path, hint=hint)
        self.code, self.line_no = code, line_no


class ConnectionLost(DeviceError):
    """The serial line to the controller went away; it may still be executing its buffer."""

    def __init__(self, message, *, last_acked=None, last_sent=None, path=None, hint=None):
        super().__init__(message, path=path, hint=hint)
        self.last_acked, self.last_sent = last_acked, last_sent


# pyserial's socket:// close sleeps 0.3 s "in case of quick reconnects, give the server some time"
# (serial/urlhandler/protocol_socket.py). The pause only matters to the next connection to the same
# server, so it is kept there: the link closes at once, and an open() of the same socket:// URL within
# RECONNECT_PAUSE_S of this process closing it waits out the rest. A job's end, a test's teardown or a
# peer that closes right after us no longer pay it.
RECONNECT_PAUSE_S = 0.3
_socket_closed_at: dict[str, float] = {}  # socket:// URL -> time.monotonic() of our last close


class _SocketLink(protocol_socket.Serial):
    """pyserial's ``socket://`` link, closed without its 0.3 s pause (see RECONNECT_PAUSE_S)."""

    def close(self):
        if self.is_open:
            if self._socket:
                try:
                    self._socket.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass  # the peer may be gone already
                self._socket.close()
                self._socket = None
            self.is_open = False


def _open_link(url: str, **kwargs) -> serial.SerialBase:
    """``serial.serial_for_url(url, **kwargs)``, with :class:`_SocketLink` for ``socket://``."""
    if not url.startswith("socket://"):
        return serial.serial_for_url(url, **kwargs)
    wait = _socket_closed_at.get(url, -RECONNECT_PAUSE_S) + RECONNECT_PAUSE_S - time.monotonic()
    if wait > 0:
        time.sleep(wait)  # a quick reconnect: give the server the time pyserial would have
    link = _SocketLink(None, **kwargs)
    link.port = url
    link.open()
    return link


class Grbl:
    """A GRBL 1.1 controller behind a pyserial URL.

    Parameters
    ----------
    url : str
        pyserial URL or device path.
    baudrate : int
        Serial speed (GRBL 1.1: 115200).
    welcome_timeout : float
        Seconds to wait for the welcome line after opening (and after a reset).
    reply_timeout : float
        Seconds of complete silence (no reply, no status report) after which the controller is
        considered gone.
    poll_hz : float
        Status polling rate while open (GRBL suggests no more than 5 Hz).
    """

    def __init__(self, url: str, *, baudrate: int = 115200, welcome_timeout: float = 3.0,
                 reply_timeout: float = 5.0, poll_hz: float = 5.0):
        self.url = url
        self.baudrate = baudrate
        self.welcome_timeout = welcome_timeout
        self.reply_timeout = reply_timeout
        self.poll_hz = poll_hz
        self.version: str | None = None
        self.build_options: str = ""
        self.planner_blocks = 15
        self.rx_buffer_size = 128
        self.settings: dict[int, float] = {}
        self.welcome: str | None = None
        self.alarm: int | None = None
        self.messages: deque[str] = deque(maxlen=200)
        self._serial = None
        self._events: queue.Queue = queue.Queue()
        self._write_lock = threading.Lock()
        self._status_cond = threading.Condition()
        self._status: GrblStatus | None = None
        self._status_count = 0
        self._wco = None
        self._welcome_event = threading.Event()
        self._closing = threading.Event()
        self._lost: str | None = None
        self._last_rx = time.monotonic()
        self._reader: threading.Thread | None = None
        self._poller: threading.Thread | None = None
        self._in_flight = 0  # lines sent and not yet answered (for command())

    # ------------------------------------------------------------------ connection
    def open(self) -> "Grbl":
        """Open the port, wait for the welcome line (sending a soft reset if none comes)."""
        try:
            # pyserial's rfc2217 client does not support a write timeout (NotImplementedError)
            extra = {} if self.url.startswith("rfc2217://") else {"write_timeout": 2.0}
            self._serial = _open_link(self.url, baudrate=self.baudrate, timeout=0.05, **extra)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceError(f"cannot open the controller port {self.url}: {exc}",
                              hint="check the cable and the --port URL (a device path, socket://HOST:PORT "
                                   "or rfc2217://HOST:PORT)") from None
        self._closing.clear()
        self._welcome_event.clear()
        self._lost = None
        self._reader = threading.Thread(target=self._read_loop, name="grbl-reader", daemon=True)
        self._reader.start()
        if not self._welcome_event.wait(self.welcome_timeout):
            # The port did not reset the controller (a network bridge, a board without DTR reset):
            # a soft reset makes it greet us, and leaves it in a known state.
            self.write_realtime(RT_RESET)
            if not self._welcome_event.wait(self.welcome_timeout):
                self.close()
                raise DeviceError(f"no GRBL welcome line from {self.url}",
                                  hint="is this a GRBL 1.1 controller at 115200 baud? Is another program "
                                       "using the port?")
        self._drain_events()
        self._poller = threading.Thread(target=self._poll_loop, name="grbl-status", daemon=True)
        self._poller.start()
        return self

    def close(self):
        """Stop the reader and poller threads and close the port."""
        self._closing.set()
        for thread in (self._poller, self._reader):
            if thread is not None and thread is not threading.current_thread():
                thread.join(timeout=2.0)
        self._poller = self._reader = None
        if self._serial is not None:
            try:
                self._serial.close()
            except (serial.SerialException, OSError):
                pass
            if isinstance(self._serial, _SocketLink):
                _socket_closed_at[self.url] = time.monotonic()
            self._serial = None

    def __enter__(self):
        return self.open() if self._serial is None else self

    def __exit__(self, *exc):
        self.close()

    @property
    def connected(self) -> bool:
        return self._serial is not None and self._lost is None

    # ------------------------------------------------------------------ threads
    def _read_loop(self):
        buf = b""
        ser = self._serial
        while not self._closing.is_set():
            try:
                chunk = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                if not self._closing.is_set():
                    self._lost = str(exc) or type(exc).__name__
                    self._events.put(("lost", self._lost))
                    with self._status_cond:
                        self._status_cond.notify_all()
                return
            if not chunk:
                continue
            self._last_rx = time.monotonic()
            buf += chunk
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                line = raw.decode("ascii", "replace").strip()
                if line:
                    self._dispatch(line)

    def _dispatch(self, line: str):
        if line.startswith("<"):
            if "WCO:" in line:
                self._wco = _wco_of(line) or self._wco
            status = parse_status(line, self._wco)
            if status is None:
                return
            with self._status_cond:
                self._status = status
                self._status_count += 1
                self._status_cond.notify_all()
            return
        if line == "ok":
            self._events.put(("ok", None))
        elif (m := _ERROR.match(line)):
            self._events.put(("error", int(m.group(1))))
        elif (m := _ALARM.match(line)):
            self.alarm = int(m.group(1))
            log.warning("controller %s", alarm_message(self.alarm))
            self._events.put(("alarm", self.alarm))
        elif _WELCOME.match(line):
            self.welcome = line
            self._welcome_event.set()
            self._events.put(("welcome", line))
        else:
            self.messages.append(line)
            if line.startswith("[MSG:"):
                log.info("controller: %s", line)
            self._events.put(("info", line))

    def _poll_loop(self):
        period = 1.0 / self.poll_hz if self.poll_hz > 0 else None
        while period and not self._closing.wait(period):
            if self._lost:
                return
            try:
                self.write_realtime(RT_STATUS)
            except DeviceError:
                return

    def _drain_events(self):
        while True:
            try:
                self._events.get_nowait()
            except queue.Empty:
                return

    # ------------------------------------------------------------------ writing
    def _write(self, data: bytes):
        if self._lost:
            raise ConnectionLost(f"lost the connection to the controller at {self.url}: {self._lost}")
        try:
            with self._write_lock:
                self._serial.write(data)
        except (serial.SerialException, OSError, AttributeError) as exc:
            self._lost = str(exc) or type(exc).__name__
            raise ConnectionLost(f"lost the connection to the controller at {self.url}: {self._lost}") from None

    def write_realtime(self, byte: bytes):
        """Send one real-time byte (``?``, ``!``, ``~``, 0x18); it bypasses GRBL's RX buffer."""
        self._write(byte)

    def feed_hold(self):
        """``!``: decelerate to a stop and hold (``Hold:1`` then ``Hold:0``)."""
        self.write_realtime(RT_HOLD)

    def soft_reset(self, timeout: float | None = None) -> None:
        """0x18 and wait for the welcome line. During motion GRBL then reports ``ALARM:3``."""
        self._welcome_event.clear()
        self.write_realtime(RT_RESET)
        if not self._welcome_event.wait(timeout or self.welcome_timeout):
            raise DeviceError(f"the controller at {self.url} did not come back after a soft reset")

    # ------------------------------------------------------------------ status
    @property
    def status(self) -> GrblStatus | None:
        """The latest status report (None before the first)."""
        return self._status

    def query_status(self, timeout: float = 1.0) -> GrblStatus:
        """Ask for a status report now and return it."""
        with self._status_cond:
            count = self._status_count
        self.write_realtime(RT_STATUS)
        return self.wait_status(lambda s: True, timeout, after=count)

    def wait_status(self, predicate: Callable[[GrblStatus], bool], timeout: float,
                    *, after: int | None = None, poll: float = 0.05) -> GrblStatus:
        """Wait until a status report satisfies ``predicate``; ask for reports every ``poll`` s."""
        deadline = time.monotonic() + timeout
        next_ask = time.monotonic() + poll
        with self._status_cond:
            seen = self._status_count if after is None else after
            while True:
                if self._status is not None and self._status_count > seen and predicate(self._status):
                    return self._status
                if self._lost:
                    raise ConnectionLost(f"lost the connection to the controller at {self.url}: {self._lost}")
                now = time.monotonic()
                if now >= deadline:
                    state = self._status.raw if self._status else "no status report"
                    raise DeviceError(f"timed out waiting for the controller (last report: {state})")
                if now >= next_ask:
                    next_ask = now + poll
                    self._status_cond.release()
                    try:
                        self.write_realtime(RT_STATUS)
                    finally:
                        self._status_cond.acquire()
                self._status_cond.wait(min(poll, max(deadline - now, 0.0)))

    def wait_hold_complete(self, timeout: float = 5.0) -> GrblStatus:
        """Wait until the machine has stopped: ``Hold:0`` (or it was not moving: ``Idle``/``Alarm``)."""
        return self.wait_status(lambda s: s.hold_complete or s.state in ("Idle", "Alarm", "Check"),
                                timeout, poll=0.02)

    def wait_idle(self, timeout: float | None = None, *, tick: Callable[[], None] | None = None) -> GrblStatus:
        """Wait until the controller is ``Idle`` in two reports in a row (its buffer has run out).

        ``tick`` is called about every 50 ms meanwhile (it may hold, resume or raise). With
        ``timeout=None`` there is no deadline (a held job may wait for its operator), but silence
        from the controller for ``reply_timeout`` still raises :class:`ConnectionLost`.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        idle_reports = 0
        while True:
            self._check_events_idle()
            if tick is not None:
                tick()
            with self._status_cond:
                count = self._status_count
            self.write_realtime(RT_STATUS)
            with self._status_cond:
                self._status_cond.wait_for(lambda: self._status_count > count or self._lost, 0.1)
                status, fresh = self._status, self._status_count > count
            if self._lost:
                raise ConnectionLost(f"lost the connection to the controller at {self.url}: {self._lost}")
            if fresh:
                if status.state == "Alarm":
                    code = self.alarm
                    raise GrblAlarm("controller alarm while finishing the job"
                                    + (f": {alarm_message(code)}" if code else ""), code=code,
                                    hint="check the machine; unlock with $X or home before the next job")
                idle_reports = idle_reports + 1 if status.state == "Idle" else 0
                if idle_reports >= 2:
                    return status
            now = time.monotonic()
            if now - self._last_rx > self.reply_timeout:
                raise ConnectionLost(f"the controller at {self.url} stopped answering "
                                     f"(nothing for {self.reply_timeout:g} s)")
            if deadline is not None and now > deadline:
                state = status.raw if status else "no status report"
                raise DeviceError(f"the controller did not finish within {timeout:g} s (last report: {state})")
            time.sleep(0.05 if status is not None and status.state != "Idle" else 0.0)

    def _check_events_idle(self):
        while True:
            try:
                kind, value = self._events.get_nowait()
            except queue.Empty:
                return
            if kind == "alarm":
                raise GrblAlarm(f"controller {alarm_message(value)}", code=value,
                                hint="check the machine; unlock with $X or home before the next job")
            if kind == "lost":
                raise ConnectionLost(f"lost the connection to the controller at {self.url}: {value}")

    def resume(self, timeout: float = 5.0):
        """``~`` once the hold has completed (``Hold:0``); GRBL ignores a resume before that."""
        status = self.wait_hold_complete(timeout)
        if status.state == "Hold":
            self.write_realtime(RT_RESUME)

    def abort(self, *, hold_timeout: float = 5.0) -> GrblStatus | None:
        """Stop the job safely: feed hold, wait for the hold, soft reset (the laser goes off: M5).

        Resetting only once the machine stands still keeps its position (a reset in motion loses
        it and raises ``ALARM:3``).
        """
        status = None
        self.feed_hold()
        try:
            status = self.wait_hold_complete(hold_timeout)
        except ConnectionLost:
            raise
        except DeviceError:
            log.warning("the hold did not complete within %.1f s; resetting anyway", hold_timeout)
        self.soft_reset()
        self._drain_events()
        return status

    # ------------------------------------------------------------------ commands
    def command(self, text: str, timeout: float | None = None) -> list[str]:
        """Send one line with nothing else in flight and wait for its ``ok``; return the lines before it.

        Raises
        ------
        GrblJobError
            The controller answered ``error:N``.
        GrblAlarm
            An alarm came instead.
        """
        self._drain_events()
        line = clean_line(text) if not text.startswith("$") else text.strip()
        self._write(line.encode("ascii") + b"\n")
        info: list[str] = []
        deadline = time.monotonic() + (timeout or self.reply_timeout)
        while True:
            try:
                kind, value = self._events.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                raise DeviceError(f"no answer from the controller to {line!r}",
                                  hint="is the controller busy or in a critical alarm? Try a reset") from None
            if kind == "ok":
                return info
            if kind == "info":
                info.append(value)
            elif kind == "error":
                raise GrblJobError(f"the controller rejected {line!r}: {error_message(value)}", code=value)
            elif kind == "alarm":
                raise GrblAlarm(f"controller {alarm_message(value)}", code=value)
            elif kind == "lost":
                raise ConnectionLost(f"lost the connection to the controller at {self.url}: {value}")
            elif kind == "welcome":
                raise DeviceError(f"the controller reset while answering {line!r}")

    def handshake(self, *, require_laser: bool = True) -> dict:
        """Read version, build options and settings; check laser mode and alarms.

        Returns
        -------
        dict
            ``version``, ``options``, ``planner_blocks``, ``rx_buffer_size``, ``settings``, ``state``.

        Raises
        ------
        DeviceError
            Laser mode is off (``$32=0``) while ``require_laser``.
        GrblAlarm
            The controller is in alarm.
        """
        status = self.query_status(timeout=2.0)
        for line in self.command("$I"):
            if line.startswith("[VER:"):
                self.version = line[5:-1].split(":")[0]
            elif line.startswith("[OPT:"):
                parts = line[5:-1].split(",")
                self.build_options = parts[0]
                if len(parts) >= 3:
                    self.planner_blocks, self.rx_buffer_size = int(parts[1]), int(parts[2])
        settings = {}
        for line in self.command("$$"):
            if (m := _SETTING.match(line)):
                settings[int(m.group(1))] = float(m.group(2))
        self.settings = settings
        if status.state == "Alarm":
            raise GrblAlarm("the controller is in alarm"
                            + (f" ({alarm_message(self.alarm)})" if self.alarm else ""),
                            code=self.alarm,
                            hint="check the machine, then unlock it ($X) or home it before cutting")
        if require_laser and int(settings.get(32, 0)) != 1:
            raise DeviceError(f"laser mode is off on the controller at {self.url} ($32={settings.get(32, 0):g})",
                              hint="enable it with $32=1 (a laser needs M4 power scaled with speed and "
                                   "off when stopped); `rig cut` does not change controller settings")
        return {"version": self.version, "options": self.build_options,
                "planner_blocks": self.planner_blocks, "rx_buffer_size": self.rx_buffer_size,
                "settings": settings, "state": status.state}

    # ------------------------------------------------------------------ streaming
    def stream(self, lines: Iterable[tuple[int, str]], *, on_sent: Callable[[int], None] | None = None,
               on_ack: Callable[[int], None] | None = None, tick: Callable[[], None] | None = None,
               mode: str = "count", stop_on_error: bool = True,
               errors: list | None = None) -> dict:
        """Stream ``(line_no, text)`` lines and return a summary once the last one is acknowledged.

        Parameters
        ----------
        lines : iterable of (int, str)
            Line numbers (for messages and callbacks) and cleaned G-code (see :func:`clean_line`).
        on_sent : callable(line_no), optional
            Called just BEFORE a line is written: a crash after it may leave that line executing.
        on_ack : callable(line_no), optional
            Called on each line's ``ok``.
        tick : callable(), optional
            Called at least every 20 ms; it may hold, resume or raise to stop the job.
        mode : {"count", "wait"}
            Character counting, or plain send-and-wait (one line in flight; for comparison).
        stop_on_error : bool
            Stop at the first ``error:N`` (raising :class:`GrblJobError`); otherwise collect them
            into ``errors`` as ``(line_no, code, message)`` (the check-mode pass).

        Raises
        ------
        GrblJobError, GrblAlarm, ConnectionLost, DeviceError
        """
        limit = self.rx_buffer_size - 1 if mode == "count" else 1 << 30  # one byte of slack, as GRBL's stream.py
        pending: deque[tuple[int, int]] = deque()
        in_buffer = 0
        sent = acked = 0
        last_acked = last_sent = None
        source = iter(lines)
        nxt = next(source, None)
        t_start = time.monotonic()
        last_tick = 0.0
        last_answer = time.monotonic()
        while True:
            now = time.monotonic()
            if tick is not None and now - last_tick >= 0.01:
                last_tick = now
                tick()
            # fill the RX buffer as far as the count allows
            while nxt is not None:
                line_no, text = nxt
                data = text.encode("ascii") + b"\n"
                if len(data) > self.rx_buffer_size:
                    raise GrblJobError(f"line {line_no} is {len(data) - 1} characters, more than the "
                                       f"controller's {self.rx_buffer_size}-byte buffer", line_no=line_no)
                eeprom = is_eeprom_write(text)
                if pending and (eeprom or pending[-1][2] or (mode == "wait") or in_buffer + len(data) > limit):
                    break
                if on_sent is not None:
                    on_sent(line_no)
                try:
                    self._write(data)
                except ConnectionLost as exc:
                    exc.last_acked, exc.last_sent = last_acked, line_no
                    raise
                pending.append((line_no, len(data), eeprom))
                in_buffer += len(data)
                sent += 1
                last_sent = line_no
                nxt = next(source, None)
            if not pending:
                break
            try:
                kind, value = self._events.get(timeout=0.01)
            except queue.Empty:
                if time.monotonic() - self._last_rx > self.reply_timeout:
                    raise ConnectionLost(
                        f"the controller at {self.url} stopped answering (nothing for {self.reply_timeout:g} s) "
                        f"after line {last_acked} was acknowledged",
                        last_acked=last_acked, last_sent=last_sent,
                        hint="check the cable and the controller's power") from None
                status = self._status
                if (status is not None and status.state == "Idle" and status.time > last_answer + 0.5
                        and time.monotonic() - last_answer > self.reply_timeout):
                    # Idle with lines unanswered: bytes were lost on the way (noise, an EEPROM stall).
                    raise DeviceError(
                        f"the controller is idle but never answered line {pending[0][0]}: "
                        f"data was lost on the serial line", hint="check the cable and the baud rate")
                continue
            last_answer = time.monotonic()
            if kind in ("ok", "error"):
                line_no, nbytes, _ = pending.popleft()
                in_buffer -= nbytes
                if kind == "ok":
                    acked += 1
                    last_acked = line_no
                    if on_ack is not None:
                        on_ack(line_no)
                    continue
                message = error_message(value)
                if not stop_on_error:
                    if errors is not None:
                        errors.append((line_no, value, message))
                    acked += 1
                    last_acked = line_no
                    continue
                raise GrblJobError(f"the controller rejected line {line_no}: {message}",
                                   line_no=line_no, code=value,
                                   hint="fix the G-code (run with --check to find every bad line first)")
            if kind == "alarm":
                raise GrblAlarm(f"controller {alarm_message(value)} (after line {last_acked} was acknowledged)",
                                code=value, line_no=last_acked,
                                hint="check the machine; unlock with $X or home before the next job")
            if kind == "lost":
                raise ConnectionLost(
                    f"lost the connection to the controller at {self.url} after line {last_acked} was "
                    f"acknowledged ({last_sent} sent): {value}",
                    last_acked=last_acked, last_sent=last_sent,
                    hint="the controller may still be running the lines in its buffer: check the machine; "
                         f"resume from line {(last_acked or 0) + 1} once it is safe")
            if kind == "welcome":
                raise DeviceError(f"the controller reset itself during the job (after line {last_acked})",
                                  hint="its position is lost: check power and wiring, home, then resume")
        return {"sent": sent, "acknowledged": acked, "last_acked": last_acked,
                "elapsed_s": time.monotonic() - t_start}

    def check(self, lines: Iterable[tuple[int, str]], *, tick=None) -> list[tuple[int, int, str]]:
        """Run ``lines`` through GRBL's check mode (``$C``): parse everything, move nothing.

        Returns the ``(line_no, code, message)`` of every rejected line (empty when all pass). Check
        mode is switched off again afterwards (GRBL then resets itself).
        """
        errors: list = []
        self.command("$C")
        try:
            self.stream(lines, tick=tick, stop_on_error=False, errors=errors)
        finally:
            self._welcome_event.clear()
            self.command("$C")
            if not self._welcome_event.wait(self.welcome_timeout):
                raise DeviceError("the controller did not reset after leaving check mode")
            self._drain_events()
        return errors


def _wco_of(line: str):
    for field in line.strip()[1:-1].split("|"):
        if field.startswith("WCO:"):
            try:
                return tuple(float(v) for v in field[4:].split(","))
            except ValueError:
                return None
    return None
