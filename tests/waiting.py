"""Waiting for something that another thread or an emulator does, without a fixed sleep.

A test waits for the state it needs, with a deadline that only a failure reaches: on a loaded
machine the wait just takes longer, and on an idle one it ends as soon as the state is there.
"""
from __future__ import annotations

import time


def wait_until(predicate, timeout: float, step: float = 0.005) -> bool:
    """Poll ``predicate()`` every ``step`` seconds; True as soon as it holds, False after ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return False


def wait_for(fetch, accept, what: str, timeout: float = 5.0, step: float = 0.005):
    """Call ``fetch()`` until ``accept(value)`` holds, and return that value.

    Raises
    ------
    AssertionError
        After ``timeout`` seconds, naming ``what`` was awaited and the last value seen.
    """
    deadline = time.monotonic() + timeout
    while True:
        value = fetch()
        if accept(value):
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}; last seen: {value!r}")
        time.sleep(step)
