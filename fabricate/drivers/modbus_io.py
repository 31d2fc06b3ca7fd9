"""Modbus TCP and RTU access to the station's I/O module: the one module that imports pymodbus.

pymodbus changes its API between minor versions (``device_id=`` replaced ``slave=`` in 3.10), so it is
pinned and every call goes through :class:`ModbusLink`. A Modbus exception response is a response
object with ``isError()``, not a Python exception; both become :class:`~geometry.errors.DeviceError`
here, so callers see one kind of failure.

The register map (:class:`RegisterMap`) defaults to the station's standard wiring, device id 1:

==================  =======  =============================================
discrete inputs     0        lid closed
                    1        emergency stop released
                    2        chiller ok
coils               0        laser enable
                    1        air assist
                    2        exhaust fan
holding registers   0        turntable target angle (0.01 degree)
input registers     0        turntable angle (0.01 degree)
                    1        turntable busy
==================  =======  =============================================
"""
from __future__ import annotations

import dataclasses
import logging
import threading

from geometry.errors import DeviceError, InputError

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class RegisterMap:
    """Addresses of the station's signals (zero-based, as on the wire)."""

    lid_closed: int = 0  # discrete input
    estop_released: int = 1  # discrete input
    chiller_ok: int = 2  # discrete input
    laser_enable: int = 0  # coil
    air_assist: int = 1  # coil
    exhaust: int = 2  # coil
    turntable_target: int = 0  # holding register, 0.01 degree
    turntable_angle: int = 0  # input register, 0.01 degree
    turntable_busy: int = 1  # input register, nonzero while moving

    @classmethod
    def from_mapping(cls, mapping: dict | None, *, path=None) -> "RegisterMap":
        """A map with the addresses in ``mapping`` replacing the defaults (unknown keys are errors)."""
        mapping = dict(mapping or {})
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(mapping) - fields)
        if unknown:
            raise InputError(f"unknown Modbus register name(s): {', '.join(unknown)}", path=path,
                             hint="known: " + ", ".join(sorted(fields)))
        for key, value in mapping.items():
            if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= 65535:
                raise InputError(f"Modbus address {key} = {value!r} must be an integer 0..65535", path=path)
        return cls(**mapping)


def parse_endpoint(spec: str) -> dict:
    """Parse an I/O address: ``HOST:PORT`` or ``tcp://HOST:PORT`` (TCP), ``rtu:DEVICE[@BAUD[:PARITY]]``
    (RTU, 8 data bits, 1 stop bit, parity ``E`` (the Modbus default), ``N`` or ``O``).

    Raises
    ------
    InputError
        The text is not one of those forms.
    """
    text = spec.strip()
    if text.startswith("rtu:"):
        device, _, serial_format = text[4:].partition("@")
        baud, _, parity = serial_format.partition(":")
        parity = (parity or "E").upper()
        if not device or parity not in ("N", "E", "O"):
            raise InputError(f"bad Modbus RTU address {spec!r}", hint="use rtu:/dev/ttyUSB1@19200 or rtu:/dev/ttyUSB1@9600:N")
        try:
            return {"kind": "rtu", "port": device, "baudrate": int(baud) if baud else 19200, "parity": parity}
        except ValueError:
            raise InputError(f"bad baud rate in {spec!r}", hint="use rtu:/dev/ttyUSB1@19200") from None
    if text.startswith("tcp://"):
        text = text[6:]
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, "502"
    try:
        port_number = int(port)
    except ValueError:
        raise InputError(f"bad Modbus TCP address {spec!r}", hint="use HOST:PORT, e.g. 192.168.1.50:502") from None
    if not host or not 0 < port_number < 65536:
        raise InputError(f"bad Modbus TCP address {spec!r}", hint="use HOST:PORT, e.g. 192.168.1.50:502")
    return {"kind": "tcp", "host": host, "port": port_number}


class ModbusLink:
    """A synchronous Modbus client (TCP or RTU) for one device id, safe to share between threads.

    Parameters
    ----------
    client : pymodbus client
        A ``ModbusTcpClient`` or ``ModbusSerialClient``.
    device_id : int
        The unit/device id of the I/O module (1 by default).
    describe : str
        How to name the link in messages.
    """

    def __init__(self, client, *, device_id: int = 1, describe: str = "Modbus device"):
        self._client = client
        self.device_id = device_id
        self.describe = describe
        self._lock = threading.Lock()

    @classmethod
    def tcp(cls, host: str, port: int = 502, *, device_id: int = 1, timeout: float = 0.5) -> "ModbusLink":
        """Connect to a Modbus TCP device."""
        from pymodbus.client import ModbusTcpClient

        client = ModbusTcpClient(host, port=port, timeout=timeout, retries=1)
        return cls(client, device_id=device_id, describe=f"Modbus TCP {host}:{port} (device {device_id})").connect()

    @classmethod
    def rtu(cls, port: str, *, baudrate: int = 19200, parity: str = "E", stopbits: int = 1,
            device_id: int = 1, timeout: float = 0.5) -> "ModbusLink":
        """Connect to a Modbus RTU device on a serial port (8 data bits; 19200 8E1 by default)."""
        from pymodbus.client import ModbusSerialClient
        from pymodbus.framer import FramerType

        client = ModbusSerialClient(port, framer=FramerType.RTU, baudrate=baudrate, bytesize=8,
                                    parity=parity, stopbits=stopbits, timeout=timeout, retries=1)
        return cls(client, device_id=device_id, describe=f"Modbus RTU {port}@{baudrate} (device {device_id})").connect()

    @classmethod
    def from_spec(cls, spec: str, *, device_id: int = 1, timeout: float = 0.5) -> "ModbusLink":
        """Connect to the device named by ``spec`` (see :func:`parse_endpoint`)."""
        endpoint = parse_endpoint(spec)
        if endpoint["kind"] == "rtu":
            return cls.rtu(endpoint["port"], baudrate=endpoint["baudrate"], parity=endpoint["parity"],
                           device_id=device_id, timeout=timeout)
        return cls.tcp(endpoint["host"], endpoint["port"], device_id=device_id, timeout=timeout)

    def connect(self) -> "ModbusLink":
        with self._lock:
            ok = self._client.connect()
        if not ok:
            raise DeviceError(f"cannot reach the station I/O at {self.describe}",
                              hint="check its power and network cable, and the --io address")
        return self

    def close(self):
        with self._lock:
            self._client.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _call(self, what: str, method: str, *args, **kwargs):
        from pymodbus.exceptions import ModbusException

        with self._lock:
            try:
                response = getattr(self._client, method)(*args, device_id=self.device_id, **kwargs)
            except (ModbusException, OSError) as exc:
                raise DeviceError(f"{self.describe}: {what} failed: {exc}",
                                  hint="check the station I/O module's power and cable") from None
        if response.isError():
            raise DeviceError(f"{self.describe}: {what} was refused: {response}",
                              hint="check the register map against the I/O module's manual")
        return response

    def read_discrete_inputs(self, address: int, count: int = 1) -> list[bool]:
        response = self._call(f"reading discrete inputs {address}..{address + count - 1}",
                              "read_discrete_inputs", address, count=count)
        return [bool(b) for b in response.bits[:count]]

    def read_coils(self, address: int, count: int = 1) -> list[bool]:
        response = self._call(f"reading coils {address}..{address + count - 1}", "read_coils", address, count=count)
        return [bool(b) for b in response.bits[:count]]

    def write_coil(self, address: int, value: bool) -> None:
        self._call(f"writing coil {address}", "write_coil", address, bool(value))

    def read_input_registers(self, address: int, count: int = 1) -> list[int]:
        response = self._call(f"reading input registers {address}..{address + count - 1}",
                              "read_input_registers", address, count=count)
        return list(response.registers[:count])

    def read_holding_registers(self, address: int, count: int = 1) -> list[int]:
        response = self._call(f"reading holding registers {address}..{address + count - 1}",
                              "read_holding_registers", address, count=count)
        return list(response.registers[:count])

    def write_register(self, address: int, value: int) -> None:
        self._call(f"writing holding register {address}", "write_register", address, int(value))
