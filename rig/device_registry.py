"""Device backends by name: the one place where the station's devices are built.

The station configuration names a backend for each device (``"sim"`` for the simulators); a
backend is a factory registered under ``(kind, name)``. The way python-microscope's device server
names its classes, a provider is a module named by a string: it is imported (with importlib, when a
backend of that name is first asked for) and registers its factories with :func:`register`. So
``rig/`` never imports ``sim/``; ``sim/devices.py`` registers the simulators under ``"sim"``, and
``rig/station_devices.py`` the station's own camera, projector and turntable under ``"station"``.

Kinds (what the factory returns):

- ``"scan"``: the scanner's camera, projector and turntable (:class:`rig.devices.ScanDevices`);
- ``"calibration_bench"``: something with ``calibrate(out_path, *, rng, camera_scale, progress)``
  that captures a calibration board and calibrates from it;
- ``"cut"``: a context manager yielding ``(port, io)``: the GRBL controller's pyserial URL (None
  if ``grbl=False``) and the station I/O's ``HOST:PORT`` (None if ``io=False``);
- ``"sample_object"``: the ``(V, F)`` of a sample object built in code (``name=...``).
"""
from __future__ import annotations

import importlib
from collections.abc import Callable

from geometry.errors import InputError

#: Backend name -> the module that registers that backend's factories when imported.
PROVIDERS: dict[str, str] = {"sim": "sim.devices", "station": "rig.station_devices"}

_FACTORIES: dict[tuple[str, str], Callable] = {}


def register(kind: str, name: str, factory: Callable) -> Callable:
    """Register ``factory`` as backend ``name`` of ``kind``; returns it (usable as a decorator body)."""
    _FACTORIES[(kind, name)] = factory
    return factory


def factory(kind: str, name: str) -> Callable:
    """The factory of backend ``name`` for ``kind``, importing its provider on first use."""
    if (kind, name) not in _FACTORIES and name in PROVIDERS:
        importlib.import_module(PROVIDERS[name])
    try:
        return _FACTORIES[(kind, name)]
    except KeyError:
        known = sorted(n for k, n in _FACTORIES if k == kind) or sorted(PROVIDERS)
        raise InputError(f"no {kind} backend called {name!r}", hint="backends: " + ", ".join(known)) from None


def open_backend(kind: str, name: str, /, **options):
    """Build backend ``name`` of ``kind`` with ``options`` (see the kinds above)."""
    return factory(kind, name)(**options)
