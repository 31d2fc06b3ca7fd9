"""Real device backends behind the Protocols of :mod:`rig.devices`.

Each heavy library is imported only by its own module: ``opencv_camera`` (cv2.VideoCapture) and
``pygame_projector`` (a fullscreen SDL window). :func:`open_devices` builds the scanner's devices
from the station configuration's device URLs.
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
