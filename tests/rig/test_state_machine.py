"""The state machine: every pair of states, legal or not, checked against an independent spec."""
from __future__ import annotations

import itertools

import pytest

from geometry.errors import JobStateError
from rig.state_diagram import mermaid
from rig.state_machine import TRANSITIONS, State, StateMachine, allowed_targets

S = State

# The spec, written out by hand from issue 7 (not derived from the table under test).
PIPELINE = [S.IDLE, S.CALIBRATING, S.SCANNING, S.MESHING, S.FOLIATING, S.LAYING_OUT, S.READY_TO_CUT,
            S.CUTTING, S.DONE]
LEGAL = {(a, b) for a, b in zip(PIPELINE, PIPELINE[1:])}
LEGAL |= {(S.IDLE, s) for s in (S.SCANNING, S.MESHING, S.FOLIATING, S.LAYING_OUT, S.READY_TO_CUT)}
LEGAL |= {(S.CUTTING, S.PAUSED), (S.PAUSED, S.CUTTING), (S.READY_TO_CUT, S.DONE)}
LEGAL |= {(s, S.IDLE) for s in (S.CALIBRATING, S.SCANNING, S.MESHING, S.FOLIATING, S.LAYING_OUT,
                                S.CUTTING, S.PAUSED, S.READY_TO_CUT, S.DONE)}
LEGAL |= {(s, S.FAULT) for s in State if s is not S.FAULT}
LEGAL |= {(S.FAULT, S.IDLE)}

ALL_PAIRS = list(itertools.product(State, State))


def test_spec_covers_the_eleven_states():
    assert [s.value for s in State] == ["idle", "calibrating", "scanning", "meshing", "foliating",
                                        "laying_out", "ready_to_cut", "cutting", "paused", "done",
                                        "fault"]


@pytest.mark.parametrize("source,target", ALL_PAIRS, ids=lambda s: s.value)
def test_every_pair(source, target):
    machine = StateMachine(source, clock=lambda: 123.0)
    if (source, target) in LEGAL:
        t = machine.move(target, "because the test says so")
        assert machine.state is target
        assert (t.source, t.target, t.reason, t.at) == (source, target, "because the test says so", 123.0)
        assert machine.history == [t]
    else:
        with pytest.raises(JobStateError) as err:
            machine.move(target, "trying")
        text = str(err.value)
        assert f"illegal transition {source.value} -> {target.value}" in text
        assert "trying" in text
        assert err.value.hint  # says what is legal instead
        assert machine.state is source and machine.history == []


def test_fault_reachable_from_everywhere_and_left_only_by_reset():
    for state in State:
        if state is S.FAULT:
            continue
        machine = StateMachine(state)
        machine.fault("interlock opened")
        assert machine.state is S.FAULT
    assert allowed_targets(S.FAULT) == (S.IDLE,)
    machine = StateMachine(S.FAULT)
    with pytest.raises(JobStateError, match="explicit reset"):
        machine.move(S.SCANNING, "just carry on")
    machine.reset("operator checked the lid")
    assert machine.state is S.IDLE


def test_reset_outside_fault_is_refused():
    with pytest.raises(JobStateError, match="only for a job in fault"):
        StateMachine(S.CUTTING).reset()


def test_reason_is_required_and_unknown_states_are_named():
    machine = StateMachine()
    with pytest.raises(JobStateError, match="needs a reason"):
        machine.move(S.SCANNING, "  ")
    with pytest.raises(JobStateError, match="unknown state 'melting'"):
        machine.move("melting", "x")
    with pytest.raises(JobStateError, match="unknown state"):
        StateMachine("nonsense")


def test_full_run_is_logged_in_order():
    machine = StateMachine()
    for target in PIPELINE[1:]:
        machine.move(target, f"to {target.value}")
    assert [t.target for t in machine.history] == PIPELINE[1:]
    assert [t.as_dict()["from"] for t in machine.history] == [s.value for s in PIPELINE[:-1]]


def test_diagram_has_every_edge_of_the_table():
    full = mermaid(fault_edges=True)
    for source, targets in TRANSITIONS.items():
        for target, label in targets.items():
            assert f"{source.value} --> {target.value}: {label}" in full
    short = mermaid()
    assert "--> fault" not in short and "note right of fault" in short
    assert short.startswith("stateDiagram-v2\n")


@pytest.mark.parametrize("doc_name", ["docs/STATION.md", "README.md"])
def test_docs_show_the_generated_diagram(doc_name):
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / doc_name).read_text()
    assert "```mermaid\n" + mermaid() + "```" in doc, "regenerate with: python -m rig.state_diagram"
