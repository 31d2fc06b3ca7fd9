"""Fixtures of the fabricate suites that run against the Modbus station emulator."""
from __future__ import annotations

import pytest

from sim.modbus_station import ModbusStationEmulator


@pytest.fixture
def station():
    """The Modbus station emulator (lid, e-stop, air, exhaust, turntable), 20x real time."""
    st = ModbusStationEmulator(time_scale=20.0)
    st.start()
    try:
        yield st
    finally:
        st.close()
