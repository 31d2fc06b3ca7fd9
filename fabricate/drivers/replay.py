"""Stand-ins for replaying a recorded capture: frames come from files, nothing moves or shows.

``rig scan --captures 'DIR/frame_%04d.png'`` decodes a capture recorded earlier (by
``rig scan --save-captures DIR`` or by another tool in the same order) with
:class:`fabricate.drivers.opencv_camera.OpenCVCamera` reading the files, a :class:`ReplayProjector`
that accepts the patterns without showing them, and a :class:`ReplayTurntable` that only keeps the
commanded angle (the recording was made at those angles).
"""
from __future__ import annotations

import math

from geometry.errors import DeviceError, InputError
from .images import check_projector_image


class ReplayProjector:
    """``rig.devices.Projector`` that checks and counts the images it is given."""

    def __init__(self, size):
        self._size = (int(size[0]), int(size[1]))
        self.shown = 0
        self._closed = False

    @property
    def size(self) -> tuple:
        return self._size

    def show(self, image) -> None:
        if self._closed:
            raise DeviceError("the replay projector is closed")
        check_projector_image(image, self._size)
        self.shown += 1

    def close(self) -> None:
        self._closed = True


class ReplayTurntable:
    """``rig.devices.Turntable`` that remembers the commanded angle."""

    def __init__(self):
        self._angle = 0.0
        self._closed = False

    @property
    def angle(self) -> float:
        return self._angle

    def move_to(self, angle: float) -> None:
        if self._closed:
            raise DeviceError("the replay turntable is closed")
        if not math.isfinite(float(angle)):
            raise InputError(f"turntable angle must be finite, got {angle}")
        self._angle = float(angle)

    def close(self) -> None:
        self._closed = True
