"""The station's state machine: one transition table over an enum, no I/O.

The coordinator (:mod:`rig.station`) does the work of a stage and then moves the machine; the
machine only decides whether a move is legal and remembers it. Every move carries a reason, and
the history of moves is what the job store keeps with the job.

The states and the forward moves come from the stage registry (:mod:`rig.stages`): each stage's
state, entered from ``idle`` and from the stage before it. Rules, all of them in
:data:`TRANSITIONS`:

- the capture-to-cut chain runs idle -> calibrating -> scanning -> meshing -> foliating ->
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

from .stages import RENAMED_STATES, STAGES


class _StateBase(str, enum.Enum):
    """States of a job on the station (the value is what the job store and ``--json`` show)."""

    @classmethod
    def _missing_(cls, value):
        # a job written before a state was renamed (``merging`` is now ``meshing``)
        renamed = RENAMED_STATES.get(value)
        return cls(renamed) if renamed is not None else None


def _members() -> list[tuple[str, str]]:
    prepare = [s.state for s in STAGES if not s.after_ready]
    cut = [s.state for s in STAGES if s.after_ready]
    values = ["idle", *prepare, "ready_to_cut", *cut, "paused", "done", "fault"]
    return [(v.upper(), v) for v in values]


#: The states: ``idle``, each stage's state (:mod:`rig.stages`) with ``ready_to_cut`` before the
#: stages that start from it, then ``paused``, ``done`` and ``fault``.
State = _StateBase("State", _members(), module=__name__, qualname="State")

S = State

#: The stage states in pipeline order: the work the coordinator does in each of them.
STAGE_STATES = tuple(State(s.state) for s in STAGES)

#: States in which the station is doing something (a process owns the job).
WORKING_STATES = frozenset(STAGE_STATES) | {S.PAUSED}


def _forward() -> dict[State, dict[State, str]]:
    """The forward moves: every stage from idle and from the stage before it (the stages after
    ``ready_to_cut`` from it), a pausable stage to ``paused`` and back."""
    forward: dict[State, dict[State, str]] = {
        S.IDLE: {}, S.READY_TO_CUT: {S.DONE: "nothing to cut", S.IDLE: "re-run"},
        S.DONE: {S.IDLE: "re-run"}, S.FAULT: {S.IDLE: "reset"}}
    previous = S.IDLE
    for stage in STAGES:
        state = State(stage.state)
        forward.setdefault(state, {})
        if stage.after_ready:
            if not _after_ready(previous):  # the first stage after the sheets are made
                forward[previous][S.READY_TO_CUT] = _done_of(previous)
                forward[S.IDLE][S.READY_TO_CUT] = "sheets on disk"
                previous = S.READY_TO_CUT
            forward[previous][state] = stage.name
        else:
            forward[S.IDLE][state] = stage.name
            if previous is not S.IDLE:
                forward[previous][state] = _done_of(previous)
        if stage.pausable:
            forward[state][S.PAUSED] = "feed hold"
            forward.setdefault(S.PAUSED, {})[state] = "resume"
        previous = state
    forward[previous][S.DONE] = _done_of(previous)
    return forward


def _done_of(state: State) -> str:
    return next(s.done for s in STAGES if s.state == state)


def _after_ready(state: State) -> bool:
    return state is S.READY_TO_CUT or any(s.after_ready for s in STAGES if s.state == state)


_FORWARD = _forward()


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
