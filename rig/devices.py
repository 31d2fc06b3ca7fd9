"""The device roles of the scanner, as small Protocols.

Real backends are drivers in :mod:`fabricate.drivers` (a camera through OpenCV's VideoCapture, a
projector as a fullscreen pygame window); simulators in :mod:`sim` (``sim.structured_light_sim.SimCamera``,
``SimProjector``; ``sim.turntable_sim.SimTurntable``). One contract test suite
(``tests/rig/test_devices.py``) runs against every backend.

Errors: a device that fails or is gone raises :class:`geometry.errors.DeviceError`; a wrong argument
(an image of the wrong size) raises :class:`geometry.errors.InputError`.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Protocol, runtime_checkable

import numpy as np

from fabricate.drivers.images import check_projector_image  # noqa: F401  (the Projector contract)
from geometry.errors import DeviceError, InputError


@runtime_checkable
class Camera(Protocol):
    """A grey-level camera."""

    @property
    def size(self) -> tuple:
        """``(width, height)`` of the frames it captures."""

    def capture(self) -> np.ndarray:
        """One fresh frame taken after the call began: ``(height, width)`` uint8 or uint16."""

    def set_exposure(self, exposure_ms: float) -> None:
        """Exposure time in milliseconds (the simulator scales its signal by it)."""

    def close(self) -> None:
        """Release the device; further captures raise DeviceError. Closing twice is harmless."""


@runtime_checkable
class Projector(Protocol):
    """A projector showing one image at a time."""

    @property
    def size(self) -> tuple:
        """``(width, height)`` of its images."""

    def show(self, image: np.ndarray) -> None:
        """Show ``image`` (``(height, width)`` uint8 grey, or ``(height, width, 3)`` uint8 RGB) and
        return once it is fully on screen and settled."""

    def close(self) -> None:
        """Release the display. Closing twice is harmless."""


@runtime_checkable
class Turntable(Protocol):
    """A rotary stage under the object."""

    @property
    def angle(self) -> float:
        """The current commanded angle, radians."""

    def move_to(self, angle: float) -> None:
        """Turn to ``angle`` radians (right-handed about the axis, up) and return once it stands."""

    def close(self) -> None:
        """Release the device. Closing twice is harmless."""


@dataclasses.dataclass
class ScanDevices:
    """The scanner's devices as a device factory built them (a simulated rig brings its truth).

    Attributes
    ----------
    camera, projector, turntable : Camera, Projector, Turntable
    rig : RigGeometry, optional
        The geometry to triangulate with (the calibration, or the simulator's truth without one).
    calibration_name : str, optional
        What ``rig`` came from, for the scan summary.
    world : optional
        A simulator's scene, with ``truth(angle)`` (the true points of a view, to grade the scan).
    turntable_from_object : (4, 4) array
        Where the simulated object stands on the turntable (identity for a real object).
    object_scale : float
        The scale the simulated object was given (1 for a real object).
    """

    camera: Camera
    projector: Projector
    turntable: Turntable | None
    rig: Any = None
    calibration_name: str | None = None
    world: Any = None
    turntable_from_object: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))
    object_scale: float = 1.0


def capture_sequence(camera: Camera, projector: Projector, patterns, *, progress=None) -> np.ndarray:
    """Show each pattern and capture one frame of it.

    Parameters
    ----------
    camera : Camera
    projector : Projector
    patterns : (n, ph, pw) uint8
    progress : callable, optional
        ``progress(fraction, message)`` after each frame.

    Returns
    -------
    images : (n, h, w) array, the camera's pixel type
    """
    patterns = np.asarray(patterns)
    if patterns.ndim != 3 or len(patterns) == 0:
        raise InputError(f"patterns must be a (n, h, w) stack, got shape {patterns.shape}")
    frames = []
    for i, pattern in enumerate(patterns):
        projector.show(pattern)
        frame = camera.capture()
        if frame is None:
            raise DeviceError(f"the camera returned no frame for pattern {i}")
        frames.append(frame)
        if progress is not None:
            progress((i + 1) / len(patterns), f"pattern {i + 1}/{len(patterns)}")
    shapes = {f.shape for f in frames}
    if len(shapes) != 1:
        raise DeviceError(f"the camera changed its frame size during the sequence: {sorted(shapes)}")
    return np.stack(frames)
