"""The frame (fabricate.framing): the outline of a sheet's burning moves, traced with the laser off
through the cut's devices (controller and station interlocks)."""
from __future__ import annotations

import pytest

from fabricate import cut_events as ev
from fabricate.framing import burn_extent, frame_program, frame_sheet
from geometry.errors import InputError, SafetyStop


@pytest.fixture
def devices():
    from sim.grbl_emulator import GrblEmulator
    from sim.modbus_station import ModbusStationEmulator

    controller = GrblEmulator(time_scale=50.0, settings={32: 1, 130: 600.0, 131: 400.0})
    station = ModbusStationEmulator(time_scale=50.0)
    port, io = controller.start_socket(), station.start()
    try:
        yield controller, station, port, io
    finally:
        controller.close()
        station.close()


def _sheet(path):
    # a rapid far out (not burnt, so not framed) and a burning square from (10, 20) to (40, 60)
    lines = ["G21G90", "M4S800", "G0X200Y300", "G0X10Y20", "G1X40Y20F1200", "G1X40Y60", "G1X10Y60",
             "G1X10Y20", "M5"]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_the_extent_is_that_of_the_burning_moves_only(tmp_path):
    assert burn_extent(list(enumerate(_sheet(tmp_path / "s.gcode").read_text().splitlines(), 1))) == \
        (10.0, 20.0, 40.0, 60.0)
    with pytest.raises(InputError, match="burns nothing"):
        burn_extent([(1, "G0X10Y10"), (2, "M3S0"), (3, "G1X20Y20F100")])


def test_the_program_never_fires_the_beam():
    lines = frame_program((10, 20, 40, 60))
    assert lines[2] == "M5S0" and lines[-1] == "M5S0"
    assert not any(w in line for line in lines for w in ("M3", "M4"))
    assert all("S0" in line for line in lines if line.startswith("G1"))


def test_a_frame_traces_the_outline_with_the_laser_off(tmp_path, devices):
    controller, station, port, io = devices
    events = []
    result = frame_sheet(_sheet(tmp_path / "sheet_01.gcode"), tmp_path / "frame.gcode", port=port, io=io,
                         listeners=[events.append])
    assert result["extent"] == [10.0, 20.0, 40.0, 60.0]
    moves = controller.executed_lines("motion")
    corners = [tuple(round(v, 3) for v in m.end[:2]) for m in moves]
    assert corners[-5:] == [(10.0, 20.0), (40.0, 20.0), (40.0, 60.0), (10.0, 60.0), (10.0, 20.0)]
    # the emulator's log: every move ran with the laser off (M5, or power 0)
    assert all(m.laser[0] == "M5" or m.laser[1] == 0 for m in moves)
    # and the station's laser enable output was never switched on
    assert not any(on for _, on in station.coil_changes("laser_enable"))
    assert any(isinstance(e, ev.SheetDone) for e in events)


def test_an_open_lid_refuses_the_frame(tmp_path, devices):
    controller, station, port, io = devices
    station.open_lid()
    with pytest.raises(SafetyStop, match="lid open"):
        frame_sheet(_sheet(tmp_path / "sheet_01.gcode"), tmp_path / "frame.gcode", port=port, io=io)
    assert not controller.executed_lines("motion")
