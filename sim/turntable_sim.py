"""A simulated turntable (``rig.devices.Turntable``).

It turns instantly (or, with ``seconds_per_turn``, sleeps as long as a real one would) and can be
given a positioning error, so that the merge stage meets the pose errors a real stepper stage has:
``angle`` reports the commanded angle, ``true_angle`` the one the object really stands at.
"""
from __future__ import annotations

import math
import time

import numpy as np

from geometry.errors import DeviceError, InputError


class SimTurntable:
    """Parameters
    ----------
    angle_error_rad : float
        Standard deviation of the positioning error of each move, radians.
    seconds_per_turn : float
        Simulated speed; 0 moves instantly.
    rng : numpy.random.Generator, optional
    """

    def __init__(self, *, angle_error_rad: float = 0.0, seconds_per_turn: float = 0.0, rng=None):
        if angle_error_rad < 0 or seconds_per_turn < 0:
            raise InputError("turntable error and speed must not be negative")
        self.angle_error_rad = float(angle_error_rad)
        self.seconds_per_turn = float(seconds_per_turn)
        self.rng = np.random.default_rng() if rng is None else rng
        self._angle = 0.0
        self._true = 0.0
        self._closed = False
        self.moves = 0

    @property
    def angle(self) -> float:
        return self._angle

    @property
    def true_angle(self) -> float:
        return self._true

    def move_to(self, angle: float) -> None:
        if self._closed:
            raise DeviceError("the simulated turntable is closed")
        angle = float(angle)
        if not math.isfinite(angle):
            raise InputError(f"turntable angle must be finite, got {angle}")
        if self.seconds_per_turn:
            time.sleep(abs(angle - self._angle) / (2 * math.pi) * self.seconds_per_turn)
        self._angle = angle
        self._true = angle + (self.rng.normal(0.0, self.angle_error_rad) if self.angle_error_rad else 0.0)
        self.moves += 1

    def close(self) -> None:
        self._closed = True
