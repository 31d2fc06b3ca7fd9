"""Waiting for something that another thread or an emulator does, without a fixed sleep."""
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
