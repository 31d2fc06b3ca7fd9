"""Cut a job: stream its sheets' G-code to GRBL with the station's interlocks watched.

:func:`cut_files` is what the station (and ``rig cut``) calls. For each sheet it:

1. reads and checks the G-code file (lines of at most 80 characters; the ``; estimated_s:`` header
   gives the time estimate for progress);
2. opens the controller, checks it (:meth:`fabricate.drivers.grbl.Grbl.handshake`: laser mode on, no alarm)
   and, with ``check=True``, first runs the whole job through GRBL's check mode;
3. switches exhaust and air assist on, then laser enable once the interlocks read safe, and arms the
   interlock watcher: a lid opened or an emergency stop pressed mid-cut means feed hold at once and
   laser enable off; the job then waits until the interlocks are closed AND the operator resumes;
4. streams by character counting, calling ``on_sent(line)`` just before each line is written and
   ``on_ack(line)`` on each ``ok`` (after a crash of this host the controller keeps running its
   buffer, so the job record needs both);
5. waits until the controller is idle, then switches laser enable, air assist and exhaust off.

Operator control (:class:`JobControl`, and :func:`sigint_pauses` for the console): the first
Ctrl-C pauses (feed hold, laser enable off), a second one aborts: feed hold, wait for the hold,
soft reset, laser off. An ``error:N`` or an alarm stops the job the same way with the line number and
GRBL's message. A lost connection stops the job, switches laser enable off, and raises a
:class:`~fabricate.drivers.grbl.ConnectionLost` that records the last acknowledged line.

What happens is also streamed to ``listeners`` as typed events (:mod:`fabricate.cut_events`):
lines sent and acknowledged, holds and resumes, a lost connection (with whether the controller
may still be moving), an alarm, a rejected line, an abort. The station follows those, never the
text of the progress messages.

Resuming from a line (``start``) sends ``M5``, restores units and a rapid to the point that line
starts from with the laser off, then restores feed, power and laser mode and streams on.
"""
from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from pathlib import Path
from typing import Callable

from geometry.errors import DeviceError, InputError, LeafweaveError, SafetyStop

from . import cut_events as ev
from .drivers.grbl import ConnectionLost, Grbl, GrblAlarm, GrblJobError
from .drivers.station_io import InterlockWatcher, StationIO
from .gcode_reader import GcodeReader, estimated_seconds, sendable

log = logging.getLogger(__name__)

MAX_LINE = 80


# ---------------------------------------------------------------------------------------------
# reading jobs
def read_gcode(path) -> dict:
    """Read a G-code file: its sendable lines with their line numbers, and the time estimate.

    The lines are read by :mod:`fabricate.gcode_reader` (:func:`~fabricate.gcode_reader.sendable`,
    :func:`~fabricate.gcode_reader.estimated_seconds`), as the checker and the resume read them.

    Returns
    -------
    dict
        ``path``, ``lines`` (list of (line_no, cleaned text), 1-based, blank and comment-only
        lines left out), ``estimated_s`` (float or None).

    Raises
    ------
    InputError
        Missing or unreadable file, a line longer than 80 characters, no G-code at all.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        raise InputError("G-code file not found", path=path) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not an ASCII G-code file (byte {exc.start})", path=path,
                         hint="GRBL takes plain ASCII G-code") from None
    except OSError as exc:
        raise InputError(f"cannot read the G-code file: {exc.strerror}", path=path) from None
    lines = []
    estimate = None
    for number, raw in enumerate(text.splitlines(), start=1):
        if len(raw) > MAX_LINE:
            raise InputError(f"line {number} has {len(raw)} characters; GRBL takes at most {MAX_LINE}",
                             path=path, hint="regenerate the sheet's G-code")
        if estimate is None:
            estimate = estimated_seconds(raw)
        cleaned = sendable(raw)
        if cleaned:
            if not cleaned.isascii() or any(ord(c) < 32 for c in cleaned) or any(c in "?!~" for c in cleaned):
                raise InputError(f"line {number} holds a character GRBL treats as a real-time command",
                                 path=path)
            lines.append((number, cleaned))
    if not lines:
        raise InputError("the file holds no G-code", path=path)
    return {"path": path, "lines": lines, "estimated_s": estimate}


def find_gcode(target) -> list[Path]:
    """The G-code files of ``target``: a ``.gcode`` file, or a folder's ``sheet_*.gcode`` (sorted)."""
    target = Path(target)
    if target.is_dir():
        files = sorted(target.glob("sheet_*.gcode")) or sorted(target.glob("*.gcode"))
        if not files:
            raise InputError("no .gcode files in this folder", path=target,
                             hint="run `rig layout` first, or give a .gcode file")
        return files
    if not target.exists():
        raise InputError("no such file or folder", path=target)
    return [target]


def resume_preamble(lines: list[tuple[int, str]], start: int) -> list[str]:
    """Lines that bring the machine to where line ``start`` begins, with the laser off on the way.

    The modal state (units, distance mode, feed, laser power and mode) and the position are followed
    through every line before ``start``; the preamble is ``M5``, a rapid there in absolute
    millimetres, then the state restored.
    """
    reader = GcodeReader()
    for _ in reader.blocks((number, text) for number, text in lines if number < start):
        pass
    state = reader.state
    mm, absolute, pos, feed, power = state.mm, state.absolute, state.position, state.feed, state.power
    mode = f"M{state.spindle}"
    out = ["M5", "G21G90", f"G0X{pos[0]:.3f}Y{pos[1]:.3f}"]
    if not mm:
        out.append("G20")
    if not absolute:
        out.append("G91")
    restore = ""
    if feed is not None:
        restore += f"F{feed:g}"
    if power is not None:
        restore += f"S{power:g}"
    if restore:
        out.append(restore)
    if mode != "M5":
        out.append(mode)
    return out


# ---------------------------------------------------------------------------------------------
# operator control
class JobControl:
    """Operator requests to a running cut. Setting flags is all it does, so signal handlers and
    other threads may call it at any time; the cutter acts on them within about 10 ms."""

    def __init__(self):
        self._pause = threading.Event()
        self._resume = threading.Event()
        self._abort = threading.Event()
        self.interrupts = 0

    def pause(self):
        self._resume.clear()
        self._pause.set()

    def resume(self):
        self._resume.set()

    def abort(self):
        self._abort.set()

    def interrupt(self):
        """Ctrl-C: the first pauses, the second aborts."""
        self.interrupts += 1
        if self.interrupts == 1:
            self.pause()
        else:
            self.abort()

    @property
    def abort_requested(self) -> bool:
        return self._abort.is_set()


@contextlib.contextmanager
def sigint_pauses(control: JobControl):
    """While inside, Ctrl-C calls ``control.interrupt()`` (pause, then abort) instead of raising."""
    if threading.current_thread() is not threading.main_thread():
        yield control
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: control.interrupt())
    try:
        yield control
    finally:
        signal.signal(signal.SIGINT, previous)


class _Aborted(Exception):
    pass


# ---------------------------------------------------------------------------------------------
# the cutter
class _Cutter:
    """One job's streaming state: the controller, the station, holds and resumes."""

    def __init__(self, grbl: Grbl, io: StationIO | None, watcher: InterlockWatcher | None,
                 control: JobControl, stop, notify: Callable[[str], None], emit: ev.Listener):
        self.grbl, self.io, self.watcher, self.control, self.stop = grbl, io, watcher, control, stop
        self.notify, self.emit = notify, emit
        self.path: str | None = None  # the sheet being cut
        self.held: str | None = None  # why the job is held, or None
        self.pauses: list[dict] = []
        self._reported = None  # the last status report passed on as a Position event
        self.laser = True  # False: a frame, which never switches laser enable on

    def _stop_requested(self) -> bool:
        if self.control.abort_requested:
            return True
        if self.stop is None:
            return False
        return self.stop.is_set() if hasattr(self.stop, "is_set") else bool(self.stop())

    def laser_enable(self, on: bool):
        if on and not self.laser:
            return
        if self.io is not None:
            self.io.set_laser_enable(on)

    def hold(self, reason: str, *, already_held: bool = False):
        if not already_held:
            self.grbl.feed_hold()
            try:
                self.laser_enable(False)
            except DeviceError as exc:
                log.error("laser enable off failed: %s", exc)
        self.held = reason
        self.pauses.append({"reason": reason, "t": time.monotonic()})
        event = ev.Held(self.path, reason, interlock=bool(self.watcher and self.watcher.trip_reason))
        self.emit(event)
        self.notify(event.describe())

    def tick(self):
        """Called by the streamer every ~10 ms: act on trips and operator requests."""
        if self._stop_requested():
            raise _Aborted()
        self._report_position()
        if self.watcher is not None and self.watcher.trip_reason and self.held is None:
            self.hold(self.watcher.trip_reason, already_held=True)  # the watcher held and cut the laser
        if self.held is None and self.control._pause.is_set():
            self.hold("paused by the operator")
        if self.held is not None and self.control._resume.is_set():
            self.control._resume.clear()
            if self.watcher is not None and not self.watcher.clear_trip():
                reason = (self.watcher.last.reason if self.watcher.last else None) or "station I/O not answering"
                self.emit(ev.ResumeRefused(self.path, reason))
                self.notify(f"cannot resume: {reason}")
                return
            self.laser_enable(True)
            self.grbl.resume(timeout=10.0)
            self.control._pause.clear()
            self.control.interrupts = 0
            if self.pauses:
                self.pauses[-1]["held_s"] = time.monotonic() - self.pauses[-1]["t"]
            self.held = None
            self.emit(ev.Resumed(self.path))
            self.notify("resumed")


    def _report_position(self):
        status = self.grbl.status
        if status is None or status is self._reported or not status.mpos:
            return
        self._reported = status
        self.emit(ev.Position(self.path, status.state, float(status.mpos[0]), float(status.mpos[1])))


def _open_io(io, io_map, device_id):
    if io is None or isinstance(io, StationIO):
        return io, False
    return StationIO.open(str(io), device_id=device_id, register_map=io_map), True


def cut_files(gcode_paths, *, port: str, io=None, check: bool = False, start: int = 0,
              on_sent: Callable[[int], None] | None = None, on_ack: Callable[[int], None] | None = None,
              stop=None, progress: Callable[[float, str], None] | None = None,
              control: JobControl | None = None, before_sheet: Callable[[int, Path], None] | None = None,
              io_map=None, io_device_id: int = 1, poll_hz: float = 25.0,
              grbl_options: dict | None = None, listeners=(), laser: bool = True) -> dict:
    """Stream a job's G-code files to the GRBL controller at ``port``, sheet after sheet.

    Parameters
    ----------
    gcode_paths : path or list of paths
        The sheets' G-code, cut in order.
    port : str
        pyserial URL of the controller.
    io : str or StationIO, optional
        The station I/O module (``HOST:PORT``, ``rtu:DEV@BAUD``, or an open :class:`StationIO`).
        None: no interlock is watched (the caller warns the operator).
    check : bool
        Run every file through GRBL's check mode first; any rejected line stops before cutting.
    start : int
        Resume the FIRST file from this line number (1-based); 0 cuts from the beginning.
    on_sent, on_ack : callable(line_no), optional
        Called just before each line is written, and on its ``ok`` (file line numbers).
    stop : threading.Event or callable, optional
        When set (or returning True) the job is aborted safely.
    progress : callable(fraction, message), optional
        Lines acknowledged, elapsed and remaining time.
    control : JobControl, optional
        Pause / resume / abort from the operator (see :func:`sigint_pauses`).
    before_sheet : callable(index, path), optional
        Called before every sheet after the first (load the next sheet).
    io_map : RegisterMap, optional
        The station's register map (the default map when None).
    listeners : sequence of callable(CutEvent), optional
        Called with every event of the cut (:mod:`fabricate.cut_events`): lines sent and
        acknowledged, holds and resumes, a lost connection, an alarm. What the job's state and
        its resume follow; the ``progress`` messages are for people.
    laser : bool
        False: laser enable stays off throughout (a frame traces the outline with the beam off,
        :mod:`fabricate.framing`); the interlocks are watched as for a cut.

    Returns
    -------
    dict
        ``sheets`` (per file: path, lines, acknowledged, estimated_s, elapsed_s), ``last_acked``,
        ``interlock_trips``, ``pauses``, ``check_errors``, ``controller``, ``timings_s``.

    Raises
    ------
    InputError
        Unreadable G-code, or check mode found bad lines.
    DeviceError
        The controller or station failed (:class:`~fabricate.drivers.grbl.ConnectionLost` records the
        last acknowledged line; :class:`~fabricate.drivers.grbl.GrblJobError` the rejected one).
    SafetyStop
        Aborted by the operator, or a controller alarm.
    """
    t_job = time.monotonic()
    paths = [gcode_paths] if isinstance(gcode_paths, (str, Path)) else list(gcode_paths)
    jobs = [read_gcode(p) for p in paths]
    if start:
        numbers = [n for n, _ in jobs[0]["lines"]]
        if start < 0 or start > numbers[-1]:
            raise InputError(f"cannot start at line {start}: the file has {numbers[-1]} lines",
                             path=jobs[0]["path"])
    control = control or JobControl()
    total_lines = sum(len(j["lines"]) for j in jobs)
    total_estimate = sum(j["estimated_s"] or 0.0 for j in jobs) if all(j["estimated_s"] for j in jobs) else None
    done_lines = 0
    summary = {"sheets": [], "last_acked": None, "interlock_trips": [], "pauses": [], "check_errors": [],
               "controller": None, "timings_s": {}}
    last_report = [0.0]

    def report(message: str, *, force: bool = False):
        if progress is None:
            return
        now = time.monotonic()
        if not force and now - last_report[0] < 0.1:
            return
        last_report[0] = now
        progress(done_lines / total_lines if total_lines else 1.0, message)

    emit = ev.emit_to(listeners)
    station, owns_station = _open_io(io, io_map, io_device_id)
    watcher = None
    cutter = None
    sent_last = [None]  # the last line recorded as sent (file numbering)
    grbl = Grbl(port, **(grbl_options or {}))
    try:
        grbl.open()
        summary["controller"] = {k: v for k, v in grbl.handshake().items() if k != "settings"}
        if station is not None:
            station.all_off()
            watcher = InterlockWatcher(station, on_trip=lambda reason: grbl.feed_hold(), poll_hz=poll_hz).start()
        cutter = _Cutter(grbl, station, watcher, control, stop, lambda m: report(m, force=True), emit)
        cutter.laser = bool(laser)

        if check:
            t_check = time.monotonic()
            for job in jobs:
                errors = grbl.check(job["lines"], tick=cutter.tick)
                summary["check_errors"] += [{"path": str(job["path"]), "line": n, "code": c, "message": m}
                                            for n, c, m in errors]
            summary["timings_s"]["check"] = time.monotonic() - t_check
            if summary["check_errors"]:
                first = summary["check_errors"][0]
                raise InputError(f"check mode rejected {len(summary['check_errors'])} line(s); the first is "
                                 f"line {first['line']}: {first['message']}", path=first["path"],
                                 hint="fix the G-code; nothing was cut")

        for index, job in enumerate(jobs):
            if index and before_sheet is not None:
                before_sheet(index, job["path"])
            lines = job["lines"]
            if index == 0 and start:
                stream_lines = [(0, text) for text in resume_preamble(lines, start)]
                stream_lines += [(n, t) for n, t in lines if n >= start]
                done_lines += sum(1 for n, _ in lines if n < start)
            else:
                stream_lines = list(lines)
            sheet = {"path": str(job["path"]), "lines": len(lines), "acknowledged": 0,
                     "estimated_s": job["estimated_s"], "start": start if index == 0 else 0}
            summary["sheets"].append(sheet)
            cutter.path = sheet["path"]
            t_sheet = time.monotonic()
            estimate = job["estimated_s"]

            def sent(line_no, path=sheet["path"]):
                if line_no <= 0:
                    return  # a line of the resume preamble
                sent_last[0] = line_no
                emit(ev.LineSent(path, line_no))
                if on_sent is not None:
                    on_sent(line_no)

            def acked(line_no, sheet=sheet, t_sheet=t_sheet, estimate=estimate, n_sheet=index):
                nonlocal done_lines
                if line_no <= 0:
                    return
                done_lines += 1
                sheet["acknowledged"] += 1
                summary["last_acked"] = {"path": sheet["path"], "line": line_no}
                emit(ev.LineAcked(sheet["path"], line_no))
                if on_ack is not None:
                    on_ack(line_no)
                elapsed = time.monotonic() - t_sheet
                fraction = sheet["acknowledged"] / max(sheet["lines"], 1)
                remaining = (estimate * (1.0 - fraction)) if estimate else (
                    elapsed * (1.0 - fraction) / fraction if fraction > 0 else None)
                report(f"sheet {n_sheet + 1}/{len(jobs)}: {sheet['acknowledged']}/{sheet['lines']} lines, "
                       f"{_clock(elapsed)} elapsed" + (f", ~{_clock(remaining)} left" if remaining is not None else ""))

            if station is not None:
                inputs = station.read_inputs()
                if not inputs.safe:
                    raise SafetyStop(f"cannot start the cut: {inputs.reason}",
                                     hint="close the lid and release the emergency stop")
                if not inputs.chiller_ok:
                    # reported, not enforced: diode lasers have no chiller and leave the input unwired
                    log.warning("the chiller does not report OK")
                    summary.setdefault("warnings", []).append("chiller not OK at the start of a sheet")
                station.extraction(True)
                cutter.laser_enable(True)
                watcher.arm()
            emit(ev.SheetStarted(sheet["path"], index, len(lines), sheet["start"]))
            try:
                grbl.stream(stream_lines, on_sent=sent, on_ack=acked, tick=cutter.tick)
                grbl.wait_idle(None, tick=cutter.tick)
            finally:
                if watcher is not None:
                    watcher.disarm()
                if station is not None:
                    station.all_off()
            sheet["elapsed_s"] = time.monotonic() - t_sheet
            emit(ev.SheetDone(sheet["path"], index))
            report(f"sheet {index + 1}/{len(jobs)} done", force=True)
        summary["interlock_trips"] = [{"reason": r} for _, r in watcher.trips] if watcher else []
        summary["pauses"] = [{k: v for k, v in p.items() if k != "t"} for p in cutter.pauses]
        summary["timings_s"]["total"] = time.monotonic() - t_job
        return summary
    except _Aborted:
        _safe_stop(grbl, station)
        last = summary["last_acked"]
        emit(ev.Aborted(last["path"] if last else None, last["line"] if last else None))
        raise SafetyStop("the job was aborted by the operator"
                         + (f" after line {last['line']} of {last['path']}" if last else ""),
                         hint=(f"resume with --start {last['line'] + 1}" if last else None)) from None
    except ConnectionLost as exc:
        _laser_off(station)
        last = summary["last_acked"]
        exc.last_acked = last
        exc.path = exc.path or (last["path"] if last else str(jobs[0]["path"]))
        # A held controller sits in feed hold with its buffer unrun; otherwise it runs on through
        # what it received, whatever became of the link.
        held = (cutter is not None and cutter.held is not None) or bool(watcher is not None and watcher.trip_reason)
        emit(ev.ConnectionLost(cutter.path if cutter is not None else exc.path, sent_last[0],
                               last["line"] if last else None, may_still_move=not held))
        raise
    except (GrblJobError, GrblAlarm) as exc:
        _safe_stop(grbl, station)
        exc.path = exc.path or (summary["sheets"][-1]["path"] if summary["sheets"] else None)
        last = summary["last_acked"]
        if isinstance(exc, GrblAlarm):
            emit(ev.Alarm(exc.path, exc.code, last["line"] if last else None))
        else:
            emit(ev.LineRejected(exc.path, exc.line_no, exc.code))
        raise
    except LeafweaveError:
        _safe_stop(grbl, station)
        raise
    except BaseException:
        _safe_stop(grbl, station)
        raise
    finally:
        if watcher is not None:
            watcher.stop()
        grbl.close()
        if station is not None:
            station.all_off()
            if owns_station:
                station.close()


def _laser_off(station):
    if station is not None:
        failures = station.all_off()
        for failure in failures:
            log.error("station output not switched off: %s", failure)


def _safe_stop(grbl: Grbl, station):
    """Laser enable off, then hold, wait for the hold, soft reset (what abort means here)."""
    _laser_off(station)
    if grbl.connected:
        try:
            grbl.abort()
        except DeviceError as exc:
            log.error("could not stop the controller cleanly: %s", exc)


def _clock(seconds: float) -> str:
    seconds = max(int(round(seconds)), 0)
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"
