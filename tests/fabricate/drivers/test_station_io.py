"""The station I/O drivers (fabricate/drivers/modbus_io.py, station_io.py) against the Modbus
station emulator, over pymodbus TCP on loopback (and RTU over a serial line)."""
from __future__ import annotations

import math
import os
import threading

import pytest

from fabricate.drivers.modbus_io import ModbusLink, RegisterMap, parse_endpoint
from fabricate.drivers.station_io import InterlockWatcher, ModbusTurntable, StationIO
from geometry.errors import DeviceError, InputError
from sim.modbus_station import ModbusStationEmulator
from tests.waiting import wait_until

pytestmark = pytest.mark.usefixtures("nothing_left_running")  # see tests/conftest.py


@pytest.fixture
def io(station):
    with StationIO.open(station.address) as handle:
        yield handle


def test_default_map_reads_inputs_and_drives_coils(station, io):
    inputs = io.read_inputs()
    assert inputs.lid_closed and inputs.estop_released and inputs.chiller_ok and inputs.safe
    station.open_lid()
    station.set_chiller(False)
    inputs = io.read_inputs()
    assert not inputs.lid_closed and not inputs.safe and not inputs.chiller_ok
    assert inputs.reason == "lid open"
    station.press_estop()
    assert io.read_inputs().reason == "emergency stop pressed and lid open"
    io.set_laser_enable(True)
    io.extraction(True)
    assert station.coils == {"laser_enable": True, "air_assist": True, "exhaust": True}
    assert io.outputs() == station.coils
    assert io.all_off() == []
    assert station.coils == {"laser_enable": False, "air_assist": False, "exhaust": False}


def test_register_map_and_endpoints_are_checked():
    assert RegisterMap.from_mapping({"lid_closed": 5}).lid_closed == 5
    with pytest.raises(InputError, match="unknown"):
        RegisterMap.from_mapping({"lid": 0})
    with pytest.raises(InputError, match="0..65535"):
        RegisterMap.from_mapping({"exhaust": -1})
    assert parse_endpoint("10.0.0.2:1502") == {"kind": "tcp", "host": "10.0.0.2", "port": 1502}
    assert parse_endpoint("tcp://host") == {"kind": "tcp", "host": "host", "port": 502}
    assert parse_endpoint("rtu:/dev/ttyUSB1@9600") == {"kind": "rtu", "port": "/dev/ttyUSB1", "baudrate": 9600,
                                                       "parity": "E"}
    assert parse_endpoint("rtu:/dev/ttyS0@19200:n")["parity"] == "N"
    with pytest.raises(InputError):
        parse_endpoint("rtu:/dev/ttyS0@19200:X")
    with pytest.raises(InputError):
        parse_endpoint("host:notaport")


class SerialPair:
    """Two pseudo-terminals joined back to back, like a null-modem cable: ``a`` and ``b`` are paths."""

    def __init__(self):
        import tty
        self._fds = []
        masters = []
        self.paths = []
        for _ in range(2):
            master, slave = os.openpty()
            tty.setraw(slave)
            self._fds += [master, slave]
            masters.append(master)
            self.paths.append(os.ttyname(slave))
        self.a, self.b = self.paths
        self._masters = masters
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._relay, daemon=True)
        self._thread.start()

    def _relay(self):
        import select
        m1, m2 = self._masters
        while not self._stop.is_set():
            readable, _, _ = select.select([m1, m2], [], [], 0.02)
            for fd in readable:
                try:
                    data = os.read(fd, 1024)
                except OSError:
                    continue
                os.write(m2 if fd == m1 else m1, data)

    def close(self):
        self._stop.set()
        self._thread.join(2)
        for fd in self._fds:
            os.close(fd)


def test_rtu_link_over_a_serial_line():
    pair = SerialPair()
    st = ModbusStationEmulator(time_scale=20.0)
    try:
        st.start_rtu(pair.a, parity="N")  # pseudo-terminals refuse parity bits; real RS-485 uses 8E1
        with StationIO.open(f"rtu:{pair.b}@19200:N") as rtu:
            assert rtu.read_inputs().safe
            st.open_lid()
            assert rtu.read_inputs().reason == "lid open"
            rtu.set_air_assist(True)
            assert st.coil("air_assist")
            ModbusTurntable(rtu, timeout=5.0).move_to(math.radians(45.0))
            assert st.angle_deg == pytest.approx(45.0)
    finally:
        st.close()
        pair.close()


def test_unreachable_station_is_a_device_error():
    import socket
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(DeviceError, match="cannot reach"):
        ModbusLink.tcp("127.0.0.1", port, timeout=0.2)


def readings(watcher, n, timeout=5.0) -> bool:
    """Wait until the watcher has read the inputs ``n`` more times (each reading a new object), so that
    what it decided on every reading before the last is done."""
    seen = [watcher.last]

    def fresh():
        if watcher.last is not seen[-1]:
            seen.append(watcher.last)
        return len(seen) > n

    return wait_until(fresh, timeout, step=0.002)


def test_watcher_polls_and_trips_once_per_opening(station, io):
    trips = []
    with pytest.raises(InputError):
        InterlockWatcher(io, poll_hz=5)
    watcher = InterlockWatcher(io, on_trip=trips.append, poll_hz=20).start()
    try:
        # it polls (how often, in wall-clock time, is measured by bench/interlock.py)
        n0 = station.requests
        assert wait_until(lambda: station.requests - n0 >= 3, 5.0)
        station.open_lid()
        assert wait_until(lambda: watcher.last.reason == "lid open", 5.0)  # it has read the lid open...
        assert readings(watcher, 1)  # ...and read again: what it did about the open lid is done
        assert trips == []  # not armed: no cut running
        station.close_lid()
        watcher.arm()
        io.set_laser_enable(True)
        station.open_lid()
        assert wait_until(lambda: trips, 5.0)
        assert readings(watcher, 3)  # three more readings of the open lid: a chance to trip again
        assert trips == ["lid open"] and not station.coil("laser_enable")
        assert not watcher.clear_trip()  # still open
        station.close_lid()
        assert watcher.wait_safe(1.0) and watcher.clear_trip()
    finally:
        watcher.stop()


def test_turntable_moves_and_reports_arrival(station, io):
    table = ModbusTurntable(io, timeout=5.0)
    table.move_to(math.radians(90.0))
    assert math.degrees(table.angle) == pytest.approx(90.0, abs=0.01)
    assert station.angle_deg == pytest.approx(90.0, abs=0.01)
    table.move_to(math.radians(-10.0))  # the shorter way round, and angles wrap
    assert math.degrees(table.angle) == pytest.approx(350.0, abs=0.01)
    station.turntable_dps = 0.0
    slow = ModbusTurntable(io, timeout=0.3)
    with pytest.raises(DeviceError, match="did not reach"):
        slow.move_to(math.radians(180.0))
    table.close()


