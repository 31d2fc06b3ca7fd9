"""A simulated station I/O module: a pymodbus TCP server on 127.0.0.1 with the default register map.

Discrete inputs 0 lid closed, 1 emergency stop released, 2 chiller ok; coils 0 laser enable,
1 air assist, 2 exhaust; holding register 0 turntable target (0.01 degree); input registers
0 turntable angle (0.01 degree), 1 turntable busy. A test opens and closes the lid, presses the
emergency stop, and reads back what the station commanded (with timestamps, :attr:`coil_history`).
The turntable turns toward its target along the shorter way at ``turntable_dps`` degrees per
second (machine time, ``time_scale`` times faster than the wall clock).

pymodbus 3.16 serves a :class:`pymodbus.simulator.SimDevice`; the device's ``action`` hook runs
on every request, which is where the simulated signals are written into (and read out of) the
registers.
"""
from __future__ import annotations

import asyncio
import threading
import time

from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

_COILS = ("laser_enable", "air_assist", "exhaust")
_INPUTS = ("lid_closed", "estop_released", "chiller_ok")


def _pack(bits) -> int:
    return sum(1 << i for i, bit in enumerate(bits) if bit)


class ModbusStationEmulator:
    """The station I/O module, simulated.

    Parameters
    ----------
    device_id : int
        Modbus device id it answers to.
    time_scale : float
        Turntable time runs this many times faster than the wall clock.
    turntable_dps : float
        Turntable speed, degrees per second.
    """

    def __init__(self, *, device_id: int = 1, time_scale: float = 1.0, turntable_dps: float = 30.0):
        self.device_id = device_id
        self.time_scale = time_scale
        self.turntable_dps = turntable_dps
        self.inputs = {"lid_closed": True, "estop_released": True, "chiller_ok": True}
        self.coils = {name: False for name in _COILS}
        self.coil_history: list[tuple[float, str, bool]] = []
        self.input_history: list[tuple[float, str, bool]] = []
        self.requests = 0
        self.address: str | None = None
        self._angle = 0.0  # degrees
        self._target = 0.0
        self._moved_at = time.monotonic()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop_future: asyncio.Future | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self, port: int = 0) -> str:
        """Serve Modbus TCP on ``127.0.0.1:port`` (0 picks a free port); return ``"127.0.0.1:PORT"``."""
        return self._start(("tcp", port))

    def start_rtu(self, device: str, *, baudrate: int = 19200, parity: str = "E") -> str:
        """Serve Modbus RTU on the serial ``device`` (e.g. one end of a pseudo-terminal pair)."""
        return self._start(("rtu", device, baudrate, parity))

    def _start(self, where) -> str:
        self._thread = threading.Thread(target=self._run, args=(where,), name="modbus-station", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0) or self._error is not None:
            self.close()
            raise RuntimeError(f"the Modbus station emulator did not start: {self._error}")
        return self.address

    def close(self):
        """Stop the server and its thread."""
        if self._loop is not None and self._stop_future is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(lambda: self._stop_future.done() or self._stop_future.set_result(True))
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _run(self, where):
        try:
            asyncio.run(self._serve(where))
        except BaseException as exc:  # reported by start()
            self._error = exc
            self._ready.set()

    async def _serve(self, where):
        self._loop = asyncio.get_running_loop()
        self._stop_future = self._loop.create_future()
        bits = [False] * 16
        device = SimDevice(
            id=self.device_id,
            simdata=([SimData(0, values=list(bits), datatype=DataType.BITS)],
                     [SimData(0, values=list(bits), datatype=DataType.BITS)],
                     [SimData(0, count=16, values=0, datatype=DataType.REGISTERS)],
                     [SimData(0, count=16, values=0, datatype=DataType.REGISTERS)]),
            action=self._action,
        )
        if where[0] == "tcp":
            server = ModbusTcpServer(device, address=("127.0.0.1", where[1]))
            await server.serve_forever(background=True)
            self.address = f"127.0.0.1:{server.transport.sockets[0].getsockname()[1]}"
        else:
            from pymodbus.framer import FramerType
            from pymodbus.server import ModbusSerialServer

            server = ModbusSerialServer(device, framer=FramerType.RTU, port=where[1], baudrate=where[2],
                                        bytesize=8, parity=where[3], stopbits=1)
            await server.serve_forever(background=True)
            self.address = f"rtu:{where[1]}@{where[2]}"
        self._ready.set()
        try:
            await self._stop_future
        finally:
            await server.shutdown()

    # ------------------------------------------------------------------ the signals
    def _set_input(self, name: str, value: bool):
        with self._lock:
            self.inputs[name] = value
            self.input_history.append((time.monotonic(), name, value))

    def open_lid(self):
        self._set_input("lid_closed", False)

    def close_lid(self):
        self._set_input("lid_closed", True)

    def press_estop(self):
        self._set_input("estop_released", False)

    def release_estop(self):
        self._set_input("estop_released", True)

    def set_chiller(self, ok: bool):
        self._set_input("chiller_ok", bool(ok))

    def coil(self, name: str) -> bool:
        with self._lock:
            return self.coils[name]

    def coil_changes(self, name: str, since: float = 0.0) -> list[tuple[float, bool]]:
        """(time, value) of every write to coil ``name`` after ``since``."""
        with self._lock:
            return [(t, v) for t, n, v in self.coil_history if n == name and t >= since]

    @property
    def angle_deg(self) -> float:
        with self._lock:
            self._update_turntable()
            return self._angle

    def _update_turntable(self):
        now = time.monotonic()
        step = self.turntable_dps * self.time_scale * (now - self._moved_at)
        self._moved_at = now
        diff = (self._target - self._angle + 180.0) % 360.0 - 180.0
        if abs(diff) <= step:
            self._angle = self._target
        else:
            self._angle = (self._angle + step * (1 if diff > 0 else -1)) % 360.0

    async def _action(self, function_code, start_address, address, count, registers, set_values):
        """pymodbus calls this on every request, before it reads or writes ``registers``."""
        with self._lock:
            self.requests += 1
            now = time.monotonic()
            if function_code == 2:  # read discrete inputs
                registers[0] = _pack(self.inputs[name] for name in _INPUTS)
            elif function_code == 1:  # read coils
                registers[0] = _pack(self.coils[name] for name in _COILS)
            elif function_code in (5, 15) and set_values is not None:  # write coil(s)
                for offset, value in enumerate(set_values):
                    if 0 <= address + offset < len(_COILS):
                        name = _COILS[address + offset]
                        self.coils[name] = bool(value)
                        self.coil_history.append((now, name, bool(value)))
            elif function_code in (6, 16) and set_values is not None:  # write holding register(s)
                if address == 0:
                    self._update_turntable()
                    self._target = (int(set_values[0]) % 36000) / 100.0
            elif function_code == 3:  # read holding registers
                registers[0] = int(round(self._target * 100)) % 36000
            elif function_code == 4:  # read input registers
                self._update_turntable()
                registers[0] = int(round(self._angle * 100)) % 36000
                registers[1] = 0 if self._angle == self._target else 1
        return None
