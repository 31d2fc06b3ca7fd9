"""The station's state machine: one transition table over an enum, no I/O.

The coordinator (:mod:`rig.station`) does the work of a stage and then moves the machine; the
machine only decides whether a move is legal and remembers it. Every move carries a reason, and
the history of moves is what the job store keeps with the job.

Rules, all of them in :data:`TRANSITIONS`:

- the capture-to-cut chain runs idle -> calibrating -> scanning -> merging -> foliating ->
  laying_out -> ready_to_cut -> cutting -> done; a job may skip calibration (a calibration file
  exists) and may start from any stage whose inputs are on disk (re-run with changed parameters,
  resume after a crash), so ``idle`` leads to every stage;
- ``cutting`` and ``paused`` alternate (feed hold, resume);
- ``abort`` takes every working state back to ``idle`` (laser off, artifacts kept);
- ``fault`` is reachable from every state and is left only by an explicit reset, to ``idle``.
"""
from __future__ import annotations

import dataclasses
import enum
import time

from geometry.errors import JobStateError


class State(str, enum.Enum):
    """States of a job on the station (the value is what the job store and ``--json`` show)."""

    IDLE = "idle"
    CALIBRATING = "calibrating"
    SCANNING = "scanning"
    MERGING = "merging"
    FOLIATING = "foliating"
    LAYING_OUT = "laying_out"
    READY_TO_CUT = "ready_to_cut"
    CUTTING = "cutting"
    PAUSED = "paused"
    DONE = "done"
    FAULT = "fault"


S = State

#: The stage states in pipeline order: the work the coordinator does in each of them.
STAGE_STATES = (S.CALIBRATING, S.SCANNING, S.MERGING, S.FOLIATING, S.LAYING_OUT, S.CUTTING)

#: States in which the station is doing something (a process owns the job).
WORKING_STATES = frozenset({S.CALIBRATING, S.SCANNING, S.MERGING, S.FOLIATING, S.LAYING_OUT,
                            S.CUTTING, S.PAUSED})

_FORWARD = {
    S.IDLE: {S.CALIBRATING: "calibrate", S.SCANNING: "scan", S.MERGING: "merge",
             S.FOLIATING: "foliate", S.LAYING_OUT: "lay out", S.READY_TO_CUT: "sheets on disk"},
    S.CALIBRATING: {S.SCANNING: "calibrated"},
    S.SCANNING: {S.MERGING: "scanned"},
    S.MERGING: {S.FOLIATING: "meshed"},
    S.FOLIATING: {S.LAYING_OUT: "strips made"},
    S.LAYING_OUT: {S.READY_TO_CUT: "sheets made"},
    S.READY_TO_CUT: {S.CUTTING: "cut", S.DONE: "nothing to cut", S.IDLE: "re-run"},
    S.CUTTING: {S.PAUSED: "feed hold", S.DONE: "all sheets cut"},
    S.PAUSED: {S.CUTTING: "resume"},
    S.DONE: {S.IDLE: "re-run"},
    S.FAULT: {S.IDLE: "reset"},
}


def _build_table() -> dict[State, dict[State, str]]:
    table = {state: dict(_FORWARD.get(state, {})) for state in State}
    for state in WORKING_STATES:
        table[state].setdefault(S.IDLE, "abort")
    for state in State:
        if state is not S.FAULT:
            table[state][S.FAULT] = "fault"
    return table


#: The one transition table: ``TRANSITIONS[source][target]`` is the label of a legal move.
TRANSITIONS: dict[State, dict[State, str]] = _build_table()


def allowed_targets(state: State) -> tuple[State, ...]:
    """Return the states reachable from ``state`` in one legal move, in enum order."""
    return tuple(t for t in State if t in TRANSITIONS[State(state)])


def is_allowed(source: State, target: State) -> bool:
    """Return True when ``source -> target`` is in the transition table."""
    return State(target) in TRANSITIONS[State(source)]


@dataclasses.dataclass(frozen=True)
class Transition:
    """One move of the machine, as logged and stored."""

    source: State
    target: State
    reason: str
    at: float  # seconds since the epoch

    def as_dict(self) -> dict:
        return {"from": self.source.value, "to": self.target.value, "reason": self.reason,
                "at": self.at}


class StateMachine:
    """The state of one job and the log of how it got there.

    Parameters
    ----------
    state : State or str, optional
        Where the machine starts (``idle`` for a new job; the stored state when a job is reopened).
    clock : callable, optional
        Returns the time stamp of a transition (``time.time`` by default; tests pass their own).
    """

    def __init__(self, state: State | str = State.IDLE, *, clock=time.time):
        self._state = _coerce(state)
        self._clock = clock
        self.history: list[Transition] = []

    @property
    def state(self) -> State:
        return self._state

    def can(self, target: State | str) -> bool:
        """Return True when moving to ``target`` now would be legal."""
        return is_allowed(self._state, _coerce(target))

    def move(self, target: State | str, reason: str) -> Transition:
        """Move to ``target`` for ``reason``; return the logged transition.

        Raises
        ------
        JobStateError
            When the transition table has no such move (the state is unchanged), or no reason is
            given.
        """
        target = _coerce(target)
        if not reason or not str(reason).strip():
            raise JobStateError(f"a transition {self._state.value} -> {target.value} needs a reason")
        if not is_allowed(self._state, target):
            legal = ", ".join(t.value for t in allowed_targets(self._state))
            hint = ("a job in fault is left only by an explicit reset (rig resume JOB)"
                    if self._state is State.FAULT else f"from {self._state.value} it can go to: {legal}")
            raise JobStateError(
                f"illegal transition {self._state.value} -> {target.value} ({reason})", hint=hint)
        transition = Transition(self._state, target, str(reason), float(self._clock()))
        self._state = target
        self.history.append(transition)
        return transition

    def fault(self, reason: str) -> Transition:
        """Move to ``fault`` from wherever the machine is (legal from every state but fault)."""
        return self.move(State.FAULT, reason)

    def reset(self, reason: str = "reset by the operator") -> Transition:
        """Leave ``fault`` for ``idle``: the only way out of a fault."""
        if self._state is not State.FAULT:
            raise JobStateError(f"reset is only for a job in fault; this job is {self._state.value}")
        return self.move(State.IDLE, reason)


def _coerce(state) -> State:
    try:
        return State(state)
    except ValueError:
        names = ", ".join(s.value for s in State)
        raise JobStateError(f"unknown state {state!r}", hint=f"states are: {names}") from None
