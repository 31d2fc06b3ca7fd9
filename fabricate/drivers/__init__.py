"""The station's device drivers, each handed its transport: a device URL, a pyserial URL
(``socket://HOST:PORT``, ``/dev/ttyUSB0``) or a Modbus ``HOST:PORT``.

- ``grbl`` (with ``grbl_codes``): the GRBL 1.1 laser controller, streamed by character counting;
- ``modbus_io`` and ``station_io``: the station I/O module (interlocks, laser enable, air, exhaust)
  and the turntable behind it, over Modbus TCP or RTU;
- ``opencv_camera``, ``pygame_projector`` and ``replay``: the scanner's camera and projector
  behind the Protocols of :mod:`rig.devices` (``images`` holds the projector's image check).

They live under ``fabricate`` because the cut streaming (:mod:`fabricate.cutting`) needs the
controller and the station I/O, and ``fabricate`` may import nothing of ``rig``; ``rig`` (the
scanner, the station) uses them from here. Each heavy library is imported only by its own module.
The contract suites are beside them, under ``tests/fabricate/drivers/``.
"""
from __future__ import annotations

from geometry.errors import DeviceError


def open_camera(url: str, **kwargs):
    """A camera from a device URL: an index (``"0"``), a video file or an image-sequence pattern."""
    from .opencv_camera import OpenCVCamera

    return OpenCVCamera(url, **kwargs)


def open_projector(display, **kwargs):
    """The projector as a fullscreen window on display number ``display``."""
    from .pygame_projector import PygameProjector

    try:
        display = int(display)
    except (TypeError, ValueError):
        raise DeviceError(f"projector display must be a display number, got {display!r}",
                          hint="set [devices] projector_display in the station configuration") from None
    return PygameProjector(display, **kwargs)
