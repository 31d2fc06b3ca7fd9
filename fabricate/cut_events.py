"""What happens during a cut, as typed events: the one stream the station and its consoles follow.

:func:`fabricate.cutting.cut_files` calls each of its ``listeners`` with every event, in order, from
the thread that streams (a listener must return quickly; one that raises stops the cut like any
other error). The station's job state and the line a cut resumes from follow from these events,
never from message text; the progress messages are for people only.

Events, all frozen dataclasses with the sheet's G-code ``path`` and the wall-clock time ``at``:

- :class:`SheetStarted`: a sheet starts streaming (``index``, ``lines``, ``start``: the line it
  resumes from, 0 from the top);
- :class:`LineSent`: ``line`` is about to be written to the controller (record it first: after a
  crash the controller runs what it received);
- :class:`LineAcked`: the controller answered ``ok`` to ``line``;
- :class:`Held`: feed hold, laser enable off (``reason``; ``interlock``: the lid or the emergency
  stop tripped, and must be closed before a resume);
- :class:`Resumed`: the hold ended, the cut goes on;
- :class:`ResumeRefused`: a resume was asked but the interlocks are not safe (``reason``);
- :class:`SheetDone`: the controller finished the sheet and is idle;
- :class:`ConnectionLost`: the link to the controller is gone (``last_sent``, ``last_acked``;
  ``may_still_move``: the controller was not held, so it goes on running what it had buffered);
- :class:`Alarm`: the controller raised alarm ``code`` (motion stopped; ``line``: the last
  acknowledged one);
- :class:`LineRejected`: the controller answered ``error:code`` to ``line``;
- :class:`Aborted`: the operator aborted (hold, soft reset, laser off);
- :class:`Position`: a new status report of the controller (``state``, machine ``x``, ``y`` in mm),
  at the driver's polling rate (about 5 Hz): where the laser is, for a console's picture.
"""
from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable


@dataclasses.dataclass(frozen=True)
class CutEvent:
    """Base of every cut event."""

    path: str | None
    at: float = dataclasses.field(default_factory=time.time, kw_only=True)


@dataclasses.dataclass(frozen=True)
class SheetStarted(CutEvent):
    index: int
    lines: int
    start: int = 0


@dataclasses.dataclass(frozen=True)
class LineSent(CutEvent):
    line: int


@dataclasses.dataclass(frozen=True)
class LineAcked(CutEvent):
    line: int


@dataclasses.dataclass(frozen=True)
class Held(CutEvent):
    reason: str
    interlock: bool = False

    def describe(self) -> str:
        """What the operator is told."""
        return f"held: {self.reason}; " + ("close it and resume" if self.interlock
                                           else "resume to continue, interrupt again to abort")


@dataclasses.dataclass(frozen=True)
class Resumed(CutEvent):
    pass


@dataclasses.dataclass(frozen=True)
class ResumeRefused(CutEvent):
    reason: str


@dataclasses.dataclass(frozen=True)
class SheetDone(CutEvent):
    index: int


@dataclasses.dataclass(frozen=True)
class ConnectionLost(CutEvent):
    last_sent: int | None
    last_acked: int | None
    may_still_move: bool


@dataclasses.dataclass(frozen=True)
class Alarm(CutEvent):
    code: int | None
    line: int | None


@dataclasses.dataclass(frozen=True)
class LineRejected(CutEvent):
    line: int | None
    code: int | None


@dataclasses.dataclass(frozen=True)
class Aborted(CutEvent):
    last_acked: int | None


@dataclasses.dataclass(frozen=True)
class Position(CutEvent):
    state: str
    x: float
    y: float


Listener = Callable[[CutEvent], None]


def emit_to(listeners) -> Listener:
    """One listener calling every one of ``listeners`` in order."""
    listeners = tuple(listeners or ())

    def emit(event: CutEvent) -> None:
        for listener in listeners:
            listener(event)

    return emit
