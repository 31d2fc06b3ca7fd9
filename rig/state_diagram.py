"""Mermaid text of the station's state diagram, generated from the one transition table.

``python -m rig.state_diagram`` prints it (for the README and docs/STATION.md). The many
``-> fault`` edges are drawn as one note, or the diagram becomes unreadable; pass
``fault_edges=True`` to draw them all.
"""
from __future__ import annotations

import sys

from .state_machine import TRANSITIONS, State


def mermaid(*, fault_edges: bool = False) -> str:
    """Return the state diagram as Mermaid ``stateDiagram-v2`` text.

    Parameters
    ----------
    fault_edges : bool
        Draw every ``X -> fault`` edge (there is one from each state); by default they are
        summarised by a note on ``fault``.
    """
    lines = ["stateDiagram-v2", f"    [*] --> {State.IDLE.value}"]
    for source in State:
        for target in State:
            label = TRANSITIONS[source].get(target)
            if label is None:
                continue
            if target is State.FAULT and not fault_edges:
                continue
            lines.append(f"    {source.value} --> {target.value}: {label}")
    lines.append(f"    {State.DONE.value} --> [*]")
    if not fault_edges:
        lines.append(f"    note right of {State.FAULT.value} : reachable from every state, "
                     "left only by reset")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    sys.stdout.write(mermaid(fault_edges="--all" in argv))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
