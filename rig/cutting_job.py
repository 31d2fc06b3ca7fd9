"""The cut stage of a job: stream its sheets with :func:`fabricate.cutting.cut_files`, recording
every line sent and acknowledged, and resume an interrupted cut from the right line.

Where to resume, and why. Each line is recorded as SENT just before it is written to the
controller, and as ACKNOWLEDGED on its ``ok``. When this process dies mid-cut, the controller keeps
executing what it has buffered (the lines it acknowledged and those still in its serial buffer):
every line before the last one recorded as sent was written whole and runs; the last one may have
been written whole, in part or not at all. So the cut resumes from the last line recorded as sent:
no line is skipped, and only that one line (in flight at the moment of the crash) may run twice.

Two things would break that, and are handled here:

- opening the port resets an Arduino-based controller (DTR) and a soft reset flushes its buffers,
  so the resume waits until the lines the controller may still have been running when the host
  died (its planner blocks plus its serial buffer) have had time to finish, computed from the
  G-code with the planner's rest-to-rest trapezoid times (an upper bound);
- a job that died while held (paused, or stopped by an interlock) never ran its buffer: the
  controller sat in feed hold. Then the first line not known executed is earlier: the resume starts
  ``planner_blocks`` lines before the last acknowledged one (those may run twice; none is skipped).

The resume itself goes through :func:`fabricate.cutting.resume_preamble` (laser off, rapid to the
line's start, modal state restored).
"""
from __future__ import annotations

import contextlib
import math
import signal
import sys
import threading
import time
from pathlib import Path

from geometry.errors import SafetyStop
from geometry.files import atomic_write_json

#: Signals that pause and resume a cut from another process (:func:`rig.aborting.signal_cut`).
PAUSE_SIGNAL = signal.SIGUSR1
RESUME_SIGNAL = signal.SIGUSR2
PLANNER_BLOCKS = 15  # GRBL 1.1 on an Uno; the handshake's $I may say otherwise for the live cut
#: The job note holding the last :class:`fabricate.cut_events.ConnectionLost` of an unfinished cut.
LINK_NOTE = "cut.connection_lost"


class OperatorAbort(KeyboardInterrupt):
    """The operator aborted the job (a second Ctrl-C during a cut, or ``rig abort``)."""


def line_times(lines, *, max_rate_mm_min: float = 6000.0, accel: float = 1000.0) -> dict[int, float]:
    """Upper bounds of each motion line's run time (from rest to rest), ``{line_no: seconds}``."""
    from fabricate.gcode_reader import GcodeReader
    from fabricate.planner import trapezoid_time

    reader = GcodeReader()
    state = reader.state
    out = {}
    for block in reader.blocks(lines):
        if block.has("X") or block.has("Y"):
            x0, y0, _ = block.start
            length = math.hypot(state.position[0] - x0, state.position[1] - y0)
            feed = state.feed_mm_min
            speed = (max_rate_mm_min if not state.motion or not feed else min(feed, max_rate_mm_min)) / 60.0
            out[block.number] = trapezoid_time(length, speed, accel) if length > 0 else 0.0
        elif block.dwell is not None:
            out[block.number] = block.dwell
    return out


def resume_point(row: dict, lines, *, kept_running: bool, blocks: int = PLANNER_BLOCKS) -> tuple[int, str]:
    """The line to resume ``row``'s file from, and why (for the operator).

    Parameters
    ----------
    row : dict
        The file's record: ``last_sent``, ``last_acked``.
    lines : list of (line_no, text)
        The file's sendable lines.
    kept_running : bool
        The host stopped while the controller was running (a crash, a lost connection): the
        controller ran everything it had received. False when it was held, reset or aborted: then
        the lines it had acknowledged into its planner may never have run.
    """
    numbers = [n for n, _ in lines]
    sent, acked = row["last_sent"], row["last_acked"]
    if sent <= 0:
        return 0, "nothing of it was sent yet"
    if not kept_running:
        start = _first_unsure(lines, acked, blocks)
        return start, (f"the cut stopped with the controller held or reset, so it did not run its buffer: "
                       f"lines after {start - 1} are not known to have run ({acked} acknowledged; up to "
                       f"{blocks} motion blocks were still in the planner and one moving); lines "
                       f"{start}..{acked} may run twice")
    return sent, (f"lines up to {sent - 1} were sent whole before the interruption and a controller runs "
                  f"what it has buffered; line {sent} was in flight (recorded just before it was written; "
                  f"{acked} acknowledged), so it may run twice and no line is skipped")


def _first_unsure(lines, acked: int, blocks: int) -> int:
    """The first line that may not have run when the controller was stopped with ``acked`` the last
    line it acknowledged: ``blocks`` motion lines back (the planner, plus the block moving), or
    just after the last laser-state change or dwell, for which GRBL empties its planner first."""
    from fabricate.gcode_reader import has_axes, parse_line, waits_for_planner

    numbers = [n for n, _ in lines]
    if acked not in numbers:
        return numbers[0]
    i = numbers.index(acked)
    motions = 0
    while i >= 0:
        words, _ = parse_line(lines[i][1])
        if waits_for_planner(words):
            return numbers[i + 1] if i + 1 < len(numbers) else numbers[i]
        if has_axes(words):
            motions += 1
            if motions > blocks:
                return numbers[i]
        i -= 1
    return numbers[0]


def drain_wait(row: dict, lines, *, blocks: int = PLANNER_BLOCKS, now: float | None = None) -> float:
    """Seconds to wait before reopening the port so the controller's leftover buffer has run out."""
    if not row.get("at") or row["last_sent"] <= 0:
        return 0.0
    times = line_times(lines)
    numbers = [n for n, _ in lines]
    acked = row["last_acked"]
    lo = numbers[max(numbers.index(acked) - blocks, 0)] if acked in numbers else numbers[0]
    bound = sum(t for n, t in times.items() if lo <= n <= row["last_sent"]) + 0.5
    now = time.time() if now is None else now
    return max(0.0, row["at"] + bound - now)


def stdin_resumes(control) -> None:
    """With a terminal on stdin, Enter resumes a paused cut (a thread reads the lines)."""
    if not (sys.stdin and sys.stdin.isatty()):
        return

    def loop():
        while True:
            line = sys.stdin.readline()
            if not line:
                return
            if control._pause.is_set():
                control.resume()

    threading.Thread(target=loop, name="resume-on-enter", daemon=True).start()


def cut_job(job, params: dict, config=None, *, devices=None, progress=None, say=print,
            interrupted=None, listeners=()) -> dict:
    """Cut every sheet of ``job`` (its ``sheets/sheet_*.gcode``), resuming where it stopped.

    ``devices`` is the job's :class:`~rig.device_set.DeviceSet` (built from ``config`` and the
    job's ``sim`` when None). ``interrupted`` is the state the job was left in by a process that
    died (None: it did not die; it stopped through an abort, a fault or a pause). ``listeners``
    are called with every event of the cut (:mod:`fabricate.cut_events`), after the job's own
    record of it. Returns the summary written to ``JOB/cut.json``.
    """
    from fabricate.cutting import JobControl, cut_files, read_gcode, sigint_pauses

    files = sorted((job.dir / "sheets").glob("sheet_*.gcode"))
    if not files:
        from geometry.errors import InputError

        raise InputError("no sheets/sheet_*.gcode to cut", path=job.dir / "sheets",
                         hint="the layout stage makes them: rig resume JOB --from layout")
    programs = {str(f.relative_to(job.dir)): read_gcode(f) for f in files}
    job.gcode_files([(rel, prog["lines"][-1][0]) for rel, prog in programs.items()])
    rows = {r["file"]: r for r in job.gcode_progress()}
    # The controller ran its whole buffer only if the host vanished while it was cutting (a crash,
    # or a lost connection while it was not held: the event says which); an abort, an alarm or a
    # hold stopped it with lines left unrun.
    lost = job.note(LINK_NOTE)
    kept_running = getattr(interrupted, "value", interrupted) == "cutting" or bool(lost and lost["may_still_move"])
    job.set_note(LINK_NOTE, None)  # read once: a later failure of this cut says its own
    summary = {"sheets": [], "resumed": [], "port": None, "simulated": False}
    control = JobControl()
    stdin_resumes(control)

    with contextlib.ExitStack() as stack:
        if devices is None:
            from .config import load_config
            from .device_set import DeviceSet

            devices = DeviceSet(config if config is not None else load_config(),
                                simulated=params.get("sim", True),
                                sim_time_scale=float(params.get("sim_time_scale", 50.0)))
        cut_devices = stack.enter_context(devices.cut_devices(port=params.get("port"), io=params.get("io")))
        port, io = cut_devices.port, cut_devices.io
        io_map, io_device_id = cut_devices.io_map, cut_devices.io_device_id
        summary["simulated"] = cut_devices.simulated
        if io is None:
            say("warning: no station I/O: no interlock is watched during this cut")
        summary["port"], summary["io"] = port, io
        stack.enter_context(sigint_pauses(control))
        stack.enter_context(_sigterm_aborts(control))
        stack.enter_context(_sigusr_pauses(control))
        for rel, program in programs.items():
            row = rows[rel]
            if row["done"]:
                say(f"cut: {rel} was cut already")
                continue
            start, why = resume_point(row, program["lines"], kept_running=kept_running)
            if start:
                wait = drain_wait(row, program["lines"])
                say(f"cut: resuming {rel} from line {start}: {why}")
                if wait > 0:
                    say(f"cut: waiting {wait:.1f} s for the controller to finish what it had buffered "
                        "(opening the port resets it)")
                    time.sleep(wait)
                summary["resumed"].append({"file": rel, "line": start, "why": why, "waited_s": wait})
            kept_running = False  # files after the interrupted one were never started

            index = list(programs).index(rel)

            def on_progress(fraction, message, rel=rel, index=index):
                if progress is not None:
                    progress((index + fraction) / len(programs), f"{Path(rel).name}: {message}")

            try:
                result = cut_files([job.dir / rel], port=port, io=io, check=bool(params.get("check")),
                                   start=start, progress=on_progress, control=control, io_map=io_map,
                                   io_device_id=io_device_id,
                                   listeners=[_JobEvents(job, rel, say), *listeners])
            except SafetyStop:
                if control.abort_requested:
                    raise OperatorAbort("aborted by the operator (laser off) during") from None
                raise
            job.file_done(rel)
            summary["sheets"].extend(result["sheets"])
            summary.setdefault("controller", result.get("controller"))
            summary.setdefault("pauses", []).extend(result.get("pauses", []))
            summary.setdefault("interlock_trips", []).extend(result.get("interlock_trips", []))
    summary["files"] = job.gcode_progress()
    atomic_write_json(job.dir / "cut.json", summary)
    return summary


class _JobEvents:
    """The job's record of a cut's events: lines sent and acknowledged, the state (cutting or
    paused), and a lost connection with whether the controller may still be moving, which the
    next run of the cut resumes by (:func:`resume_point`)."""

    def __init__(self, job, rel: str, say):
        self.job, self.rel, self.say = job, rel, say

    def __call__(self, event) -> None:
        from fabricate import cut_events as ev

        job = self.job
        if isinstance(event, ev.LineSent):
            job.line_sent(self.rel, event.line)
        elif isinstance(event, ev.LineAcked):
            job.line_acked(self.rel, event.line)
        elif isinstance(event, ev.Held) and job.state == "cutting":
            job.move("paused", event.reason)
            self.say(f"cut: {event.describe()} (Enter resumes, Ctrl-C again aborts)")
        elif isinstance(event, ev.Resumed) and job.state == "paused":
            job.move("cutting", "resumed by the operator")
            self.say("cut: resumed")
        elif isinstance(event, ev.ConnectionLost):
            job.set_note(LINK_NOTE, {"file": self.rel, "last_sent": event.last_sent,
                                     "last_acked": event.last_acked, "may_still_move": event.may_still_move})


@contextlib.contextmanager
def _sigterm_aborts(control):
    """``rig abort`` sends SIGTERM: during a cut that means a safe abort, not a sudden exit."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: control.abort())
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _sigusr_pauses(control):
    """SIGUSR1 pauses and SIGUSR2 resumes the cut (:func:`rig.aborting.signal_cut`: the web
    console's pause and resume buttons, for a cut run by another process)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = (signal.signal(PAUSE_SIGNAL, lambda signum, frame: control.pause()),
                signal.signal(RESUME_SIGNAL, lambda signum, frame: control.resume()))
    try:
        yield
    finally:
        signal.signal(PAUSE_SIGNAL, previous[0])
        signal.signal(RESUME_SIGNAL, previous[1])
