"""Station I/O: interlocks, laser enable, air assist, exhaust and the turntable, over Modbus.

- :class:`StationIO` reads the lid, emergency-stop and chiller inputs and drives the laser-enable,
  air-assist and exhaust coils (addresses from a :class:`~fabricate.drivers.modbus_io.RegisterMap`).
- :class:`InterlockWatcher` polls the inputs on its own thread (25 Hz by default, never below 10 Hz).
  While armed (during a cut), an opened lid, a pressed emergency stop or a station that stops
  answering calls ``on_trip(reason)`` at once (the cutter's feed hold) and switches laser enable
  off. It trips once per opening; the job resumes only when the inputs are safe again and the
  operator asks (that part is the cutter's, :mod:`fabricate.cutting`).
- :class:`ModbusTurntable` turns the rotary stage and waits until it stands at the angle. It has
  the shape of ``rig.devices.Turntable`` (``angle`` property in radians, ``move_to``, ``close``)
  without importing ``rig``: ``fabricate`` sits below it.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from typing import Callable

from geometry.errors import DeviceError, InputError

from .modbus_io import ModbusLink, RegisterMap

log = logging.getLogger(__name__)

MIN_POLL_HZ = 10.0


@dataclasses.dataclass(frozen=True)
class StationInputs:
    """One reading of the station's inputs."""

    lid_closed: bool
    estop_released: bool
    chiller_ok: bool
    time: float = 0.0

    @property
    def safe(self) -> bool:
        """True when the laser may run: lid closed and emergency stop released."""
        return self.lid_closed and self.estop_released

    @property
    def reason(self) -> str | None:
        """Why it is not safe ("lid open", "emergency stop pressed"), or None."""
        reasons = []
        if not self.estop_released:
            reasons.append("emergency stop pressed")
        if not self.lid_closed:
            reasons.append("lid open")
        return " and ".join(reasons) or None


class StationIO:
    """The station's I/O module.

    Parameters
    ----------
    link : ModbusLink
        The Modbus connection (TCP or RTU).
    register_map : RegisterMap, optional
        Signal addresses; the station's default map when None.
    """

    def __init__(self, link: ModbusLink, register_map: RegisterMap | None = None):
        self.link = link
        self.map = register_map or RegisterMap()
        m = self.map
        self._di_first = min(m.lid_closed, m.estop_released, m.chiller_ok)
        self._di_count = max(m.lid_closed, m.estop_released, m.chiller_ok) - self._di_first + 1

    @classmethod
    def open(cls, spec: str, *, device_id: int = 1, register_map: RegisterMap | None = None,
             timeout: float = 0.5) -> "StationIO":
        """Connect to the I/O module at ``spec`` (``HOST:PORT``, ``tcp://HOST:PORT``, ``rtu:DEV@BAUD``)."""
        return cls(ModbusLink.from_spec(spec, device_id=device_id, timeout=timeout), register_map)

    def close(self):
        self.link.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def read_inputs(self) -> StationInputs:
        """Read lid, emergency stop and chiller in one request."""
        bits = self.link.read_discrete_inputs(self._di_first, self._di_count)
        m, f = self.map, self._di_first
        return StationInputs(bits[m.lid_closed - f], bits[m.estop_released - f], bits[m.chiller_ok - f],
                             time.monotonic())

    def set_laser_enable(self, on: bool):
        self.link.write_coil(self.map.laser_enable, on)

    def set_air_assist(self, on: bool):
        self.link.write_coil(self.map.air_assist, on)

    def set_exhaust(self, on: bool):
        self.link.write_coil(self.map.exhaust, on)

    def outputs(self) -> dict:
        """Read back the three coils: ``laser_enable``, ``air_assist``, ``exhaust``."""
        m = self.map
        return {"laser_enable": self.link.read_coils(m.laser_enable)[0],
                "air_assist": self.link.read_coils(m.air_assist)[0],
                "exhaust": self.link.read_coils(m.exhaust)[0]}

    def extraction(self, on: bool):
        """Air assist and exhaust together: on before a cut, off after it."""
        self.set_exhaust(on)
        self.set_air_assist(on)

    def all_off(self) -> list[str]:
        """Laser enable, air assist and exhaust off; best effort. Returns the failures (empty if none)."""
        failures = []
        for name, setter in (("laser enable", self.set_laser_enable), ("air assist", self.set_air_assist),
                             ("exhaust", self.set_exhaust)):
            try:
                setter(False)
            except DeviceError as exc:
                failures.append(f"{name}: {exc}")
        return failures


class InterlockWatcher:
    """Poll the interlocks on a thread; trip a feed hold and laser-enable off when one opens.

    Parameters
    ----------
    io : StationIO
        The station's I/O.
    on_trip : callable(reason: str)
        Called from the watcher thread at the moment an interlock opens while armed, before the laser
        enable is switched off: make it fast (a feed hold is one serial byte).
    poll_hz : float
        Polling rate, at least 10 Hz.
    """

    def __init__(self, io: StationIO, *, on_trip: Callable[[str], None] | None = None, poll_hz: float = 25.0):
        if poll_hz < MIN_POLL_HZ:
            raise InputError(f"interlock polling at {poll_hz:g} Hz is too slow", hint="use at least 10 Hz")
        self.io = io
        self.on_trip = on_trip
        self.poll_hz = poll_hz
        self.last: StationInputs | None = None
        self.trip_reason: str | None = None  # set while a trip has not been cleared
        self.trips: list[tuple[float, str]] = []
        self.error: str | None = None
        self._armed = threading.Event()
        self._stop = threading.Event()
        self._changed = threading.Condition()
        self._thread: threading.Thread | None = None

    def start(self) -> "InterlockWatcher":
        self.last = self.io.read_inputs()  # fails loudly now if the station is unreachable
        self._thread = threading.Thread(target=self._run, name="interlock-watcher", daemon=True)
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def arm(self):
        """Watch for trips (a cut is running)."""
        self._armed.set()

    def disarm(self):
        self._armed.clear()

    @property
    def safe(self) -> bool:
        """The latest reading says lid closed and emergency stop released (and the station answers)."""
        return self.last is not None and self.last.safe and self.error is None

    def clear_trip(self) -> bool:
        """Forget the trip if the interlocks are closed again; True if cleared."""
        if self.safe:
            self.trip_reason = None
            return True
        return False

    def wait_safe(self, timeout: float) -> bool:
        """Block until the interlocks read safe (or ``timeout``)."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not self.safe:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._changed.wait(remaining)
        return True

    def _run(self):
        period = 1.0 / self.poll_hz
        next_poll = time.monotonic()
        while not self._stop.is_set():
            try:
                reading = self.io.read_inputs()
                self.error = None
            except DeviceError as exc:
                reading = None
                self.error = str(exc)
            with self._changed:
                if reading is not None:
                    self.last = reading
                self._changed.notify_all()
            reason = reading.reason if reading is not None else f"station I/O not answering ({self.error})"
            if reason and self._armed.is_set() and self.trip_reason is None:
                self._trip(reason)
            next_poll += period
            delay = next_poll - time.monotonic()
            if delay < 0:
                next_poll = time.monotonic()
                delay = 0
            self._stop.wait(delay)

    def _trip(self, reason: str):
        self.trip_reason = reason
        self.trips.append((time.monotonic(), reason))
        log.warning("interlock: %s: feed hold, laser enable off", reason)
        try:
            if self.on_trip is not None:
                self.on_trip(reason)
        except Exception as exc:  # the laser must still go off, and the watcher keep watching
            log.error("interlock trip action failed: %s", exc)
        finally:
            try:
                self.io.set_laser_enable(False)
            except DeviceError as exc:
                log.error("could not switch laser enable off: %s", exc)


class ModbusTurntable:
    """The turntable behind the station's I/O module (``rig.devices.Turntable`` shape).

    The target goes to a holding register and the angle comes back from an input register, both
    in 0.01 degree; a second input register is nonzero while the table moves.

    Parameters
    ----------
    io : StationIO or ModbusLink
        Where the registers are.
    register_map : RegisterMap, optional
        Only needed with a bare ``ModbusLink``.
    tolerance_rad : float
        How close to the target counts as arrived.
    timeout : float
        Seconds a move may take before it is a :class:`DeviceError`.
    """

    def __init__(self, io, register_map: RegisterMap | None = None, *, tolerance_rad: float = math.radians(0.05),
                 timeout: float = 60.0, poll_s: float = 0.02):
        self.link = io.link if isinstance(io, StationIO) else io
        self.map = register_map or (io.map if isinstance(io, StationIO) else RegisterMap())
        self.tolerance_rad = tolerance_rad
        self.timeout = timeout
        self.poll_s = poll_s
        self._closed = False

    def _read(self) -> tuple[float, bool]:
        m = self.map
        first = min(m.turntable_angle, m.turntable_busy)
        count = max(m.turntable_angle, m.turntable_busy) - first + 1
        regs = self.link.read_input_registers(first, count)
        return math.radians(regs[m.turntable_angle - first] / 100.0), bool(regs[m.turntable_busy - first])

    @property
    def angle(self) -> float:
        """The table's measured angle, radians in [0, 2 pi)."""
        return self._read()[0]

    def move_to(self, angle: float) -> None:
        """Turn to ``angle`` radians and return once the table stands there."""
        if self._closed:
            raise DeviceError("the turntable is closed")
        target = int(round(math.degrees(angle) * 100.0)) % 36000
        self.link.write_register(self.map.turntable_target, target)
        goal = math.radians(target / 100.0)
        deadline = time.monotonic() + self.timeout
        while True:
            current, busy = self._read()
            error = abs((current - goal + math.pi) % (2 * math.pi) - math.pi)
            if not busy and error <= self.tolerance_rad:
                return
            if time.monotonic() > deadline:
                raise DeviceError(f"the turntable did not reach {math.degrees(goal):.2f} degrees within "
                                  f"{self.timeout:g} s (at {math.degrees(current):.2f}, busy={busy})",
                                  hint="check that nothing blocks the table and that its drive is powered")
            time.sleep(self.poll_s)

    def close(self) -> None:
        """Release the table (the Modbus link belongs to whoever opened it). Closing twice is harmless."""
        self._closed = True
