"""Repository-wide pytest options.

Contract suites run against the simulators by default; real hardware takes part only when asked:

    pytest tests/fabricate --hardware-port /dev/ttyUSB0 --hardware-io 192.168.1.50:502

Hardware runs move the machine (small relative moves, laser off). Keep this file small and generic;
suite-specific fixtures belong in the suites' own files.
"""
from __future__ import annotations

import os
import threading
import time

import pytest


def pytest_addoption(parser):
    group = parser.getgroup("leafweave hardware")
    group.addoption("--hardware-port", metavar="URL", default=None,
                    help="pyserial URL of a real GRBL controller for the contract suites "
                         "(e.g. /dev/ttyUSB0, socket://HOST:PORT); omitted: simulators only")
    group.addoption("--hardware-io", metavar="HOST:PORT", default=None,
                    help="Modbus TCP address of a real station I/O module for the contract suites")


@pytest.fixture(scope="session")
def hardware_port(request):
    """The ``--hardware-port`` URL, or None."""
    return request.config.getoption("--hardware-port")


@pytest.fixture(scope="session")
def hardware_io(request):
    """The ``--hardware-io`` HOST:PORT, or None."""
    return request.config.getoption("--hardware-io")


@pytest.fixture
def nothing_left_running():
    """Every thread, socket and descriptor a test opens is closed when it ends.

    The device suites use it (``pytest.mark.usefixtures("nothing_left_running")``): servers,
    emulators and serial ports must not outlive the test that opened them.
    """
    threads = set(threading.enumerate())
    fds = set(os.listdir("/proc/self/fd"))
    yield
    deadline = time.monotonic() + 3.0
    while True:
        extra_threads = [t.name for t in threading.enumerate() if t not in threads and t.is_alive()]
        extra_fds = set(os.listdir("/proc/self/fd")) - fds
        if not extra_threads and not extra_fds or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert not extra_threads, f"threads left running: {extra_threads}"
    assert not extra_fds, f"descriptors left open: {sorted(extra_fds)}"
