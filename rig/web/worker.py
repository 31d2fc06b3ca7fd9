"""The process that runs one job for the web console: ``python -m rig.web.worker --jobs DIR JOB``.

Each job runs in its own process, owned by the server: the job store records it as the job's
``owner_pid``, so ``rig abort`` and ``rig status`` in a terminal see it as they see ``rig run``,
and a browser that closes changes nothing. The stages run as ``rig run`` runs them
(:class:`rig.station.Station`); what a console shows beyond the job store's records (the running
stage's progress, the laser's position) is kept in the job's notes, a few times a second.
"""
from __future__ import annotations

import argparse
import contextlib
import sys
import time

from geometry.errors import LeafweaveError

#: Job notes the worker keeps for the console (read by :mod:`rig.web.live`).
PROGRESS_NOTE = "web.progress"
POSITION_NOTE = "cut.position"
NOTE_PERIOD_S = 0.25  # at most four writes a second of each note


class NoteReporter:
    """A :class:`rig.progress.ProgressReporter` stand-in that keeps progress in a job note."""

    quiet = True

    def __init__(self, job, stream=sys.stderr):
        self.job, self.stream = job, stream
        self._last = 0.0

    @contextlib.contextmanager
    def stage(self, name: str):
        def progress(fraction: float, message: str = "") -> None:
            now = time.monotonic()
            if now - self._last < NOTE_PERIOD_S and fraction < 1.0:
                return
            self._last = now
            self.job.set_note(PROGRESS_NOTE, {"stage": name, "fraction": min(max(float(fraction), 0.0), 1.0),
                                              "message": str(message)[:120], "at": time.time()})

        progress(0.0, "starting")
        yield progress
        progress(1.0, "done")

    def message(self, text: str) -> None:
        print(text, file=self.stream, flush=True)


class PositionNotes:
    """A cut listener: the laser's position from the controller's status reports, into a note."""

    def __init__(self, job):
        self.job = job
        self._last = 0.0

    def __call__(self, event) -> None:
        from fabricate.cut_events import Position

        if not isinstance(event, Position):
            return
        now = time.monotonic()
        if now - self._last < NOTE_PERIOD_S:
            return
        self._last = now
        self.job.set_note(POSITION_NOTE, {"file": event.path, "state": event.state, "x": event.x,
                                          "y": event.y, "at": event.at})


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rig.web.worker")
    parser.add_argument("--jobs", required=True)
    parser.add_argument("--config")
    parser.add_argument("--sim", action="store_true")
    parser.add_argument("--resume", action="store_true", help="finish a stopped job (rig resume)")
    parser.add_argument("job")
    args = parser.parse_args(argv)
    from rig.cli import _ignore_cut_signals
    from rig.config import load_config
    from rig.cutting_job import OperatorAbort
    from rig.jobstore import JobStore
    from rig.station import Station

    _ignore_cut_signals()
    config = load_config(args.config, sim=args.sim)
    store = JobStore(args.jobs)
    job = store.job(args.job)
    station = Station(config, store, NoteReporter(job))
    station.listeners.append(PositionNotes(job))
    try:
        station.run(job, resume=args.resume)
    except OperatorAbort as exc:
        print(f"job {job.id}: aborted ({exc})", file=sys.stderr)
        return 130
    except LeafweaveError as exc:
        print(f"job {job.id}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    finally:
        job.set_note(PROGRESS_NOTE, None)
    try:
        from rig.pictures import ensure_pictures

        ensure_pictures(job, say=lambda text: print(text, file=sys.stderr))
    except Exception as exc:  # pictures are for people; the job itself is done
        print(f"job {job.id}: pictures not rendered: {exc!r}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
