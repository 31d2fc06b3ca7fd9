"""Errors a user can cause, with the exit code the console reports for each.

They live in ``geometry`` because it is the lowest layer: ``fabricate``, ``rig`` and ``sim`` may all
import it, while ``geometry`` imports none of them. The console (``rig.cli``) turns any of these into
one clear message and its exit code, never a traceback.

Exit codes (documented in the README):

==== ============================================================
0    success
1    internal error (a bug: reported with a traceback)
2    usage error (wrong command-line arguments)
3    bad input: a file or argument the user gave is wrong
4    device error: a controller, camera or I/O module failed
5    safety stop: interlock open, emergency stop, alarm
6    job state: the job cannot do that now (illegal transition)
130  interrupted by the operator (Ctrl-C)
==== ============================================================
"""
from __future__ import annotations


class LeafweaveError(Exception):
    """Base of every error meant for a person, not a debugger.

    Parameters
    ----------
    message : str
        What is wrong, in one sentence.
    path : str or os.PathLike, optional
        The file or folder the problem is in.
    hint : str, optional
        What to do about it.
    """

    exit_code = 1

    def __init__(self, message: str, *, path=None, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.path = None if path is None else str(path)
        self.hint = hint

    def __str__(self) -> str:
        text = f"{self.path}: {self.message}" if self.path else self.message
        if self.hint:
            text += f"\n  hint: {self.hint}"
        return text


class InputError(LeafweaveError):
    """A file or an argument the user gave is wrong (unreadable, malformed, out of range)."""

    exit_code = 3


class DeviceError(LeafweaveError):
    """A device (GRBL controller, camera, projector, Modbus station) failed or is unreachable."""

    exit_code = 4


class SafetyStop(LeafweaveError):
    """Motion was stopped for safety: interlock open, emergency stop, controller alarm."""

    exit_code = 5


class JobStateError(LeafweaveError):
    """The job cannot do what was asked in its current state."""

    exit_code = 6
