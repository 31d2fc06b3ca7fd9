"""Progress bars for long stages (rich), quiet when the output is not a terminal or is JSON.

The stages take an optional callable ``progress(fraction, message)`` (docs/CONTRACTS.md); a
:class:`ProgressReporter` hands one out per stage and draws it as a rich progress bar on stderr,
so standard output stays clean for ``--json``.
"""
from __future__ import annotations

import contextlib
import sys
import time


class ProgressReporter:
    """Hands out stage progress callbacks.

    Parameters
    ----------
    enabled : bool or None
        Draw bars. None: only when ``stream`` is a terminal. Never when not a terminal.
    stream : file, optional
        Where bars and stage lines go (stderr by default).
    quiet : bool
        No bars and no stage lines at all (``--json``).
    """

    def __init__(self, enabled: bool | None = None, *, stream=None, quiet: bool = False):
        self.stream = stream or sys.stderr
        self.quiet = quiet
        if quiet:
            enabled = False
        isatty = getattr(self.stream, "isatty", lambda: False)()
        self.enabled = isatty if enabled is None else bool(enabled and isatty)
        self._progress = None
        if self.enabled:
            from rich.console import Console
            from rich.progress import (BarColumn, Progress, TextColumn, TimeElapsedColumn)

            self._progress = Progress(
                TextColumn("[bold]{task.fields[stage]:<9}"), BarColumn(),
                TextColumn("{task.percentage:>3.0f}%"), TimeElapsedColumn(),
                TextColumn("{task.description}"),
                console=Console(file=self.stream), transient=False)

    @contextlib.contextmanager
    def stage(self, name: str):
        """Yield ``progress(fraction, message)`` for one stage; the bar completes when it ends."""
        if self._progress is None:
            yield _quiet
            return
        task = self._progress.add_task("", total=1.0, stage=name)
        last = [0.0]

        def progress(fraction: float, message: str = "") -> None:
            now = time.monotonic()
            fraction = min(max(float(fraction), 0.0), 1.0)
            # rich redraws on its own thread; updating more than ~20 times a second only costs time
            if now - last[0] < 0.05 and fraction < 1.0:
                return
            last[0] = now
            self._progress.update(task, completed=fraction, description=str(message)[:60])

        self._progress.start()
        try:
            yield progress
            self._progress.update(task, completed=1.0)
        finally:
            self._progress.stop()

    def message(self, text: str) -> None:
        """A line for the operator (on the progress stream, not on standard output)."""
        if self.quiet:
            return
        if self._progress is not None:
            self._progress.console.print(text, markup=False, highlight=False)
        else:
            print(text, file=self.stream, flush=True)


def _quiet(fraction: float, message: str = "") -> None:
    return None
