"""The typed events of a cut (fabricate.cut_events), streamed by fabricate.cutting.cut_files."""
from __future__ import annotations

import threading

import pytest

from fabricate import cut_events as ev
from fabricate.cutting import JobControl, cut_files, read_gcode


@pytest.fixture
def devices():
    from sim.grbl_emulator import GrblEmulator
    from sim.modbus_station import ModbusStationEmulator

    controller = GrblEmulator(time_scale=20.0, settings={32: 1})
    station = ModbusStationEmulator(time_scale=20.0)
    controller.start_socket()
    station.start()
    try:
        yield controller, station
    finally:
        controller.close()
        station.close()


def _job(path, moves: int = 120):
    lines = ["G21 G90", "M4 S500", "F1200"] + [f"G1 X{(k % 20) + 1} Y{k // 20}" for k in range(moves)] + ["M5"]
    path.write_text("\n".join(lines) + "\n")
    return [n for n, _ in read_gcode(path)["lines"]]


def test_an_interlock_hold_and_resume_arrive_as_events_in_order(tmp_path, devices):
    controller, station = devices
    numbers = _job(tmp_path / "sheet_01.gcode")
    control = JobControl()
    events = []

    def listen(event):
        events.append(event)
        if isinstance(event, ev.LineAcked) and event.line == 40:
            station.open_lid()
        elif isinstance(event, ev.Held):
            station.close_lid()
            threading.Timer(0.3, control.resume).start()  # once the watcher has seen the lid closed

    guard = threading.Timer(30.0, control.abort)  # a resume that never comes fails, not hangs
    guard.start()
    try:
        cut_files([tmp_path / "sheet_01.gcode"], port=controller.url, io=station.address, control=control,
                  listeners=[listen])
    finally:
        guard.cancel()
    # lines and positions are the stream's samples; the rest is what happened, in order
    kinds = [type(e) for e in events if not isinstance(e, (ev.LineSent, ev.LineAcked, ev.Position))]
    assert kinds == [ev.SheetStarted, ev.Held, ev.Resumed, ev.SheetDone]
    # the controller's status reports arrive as positions: moving, held at the lid, and back
    positions = [e for e in events if isinstance(e, ev.Position)]
    assert {"Run", "Hold"} <= {e.state for e in positions}
    assert all(0.0 <= e.x <= 21.0 and 0.0 <= e.y <= 6.0 for e in positions)
    held = next(e for e in events if isinstance(e, ev.Held))
    assert held.interlock and held.reason == "lid open" and held.path.endswith("sheet_01.gcode")
    # every line is announced before it is written, and acknowledged once, in file order
    sent = [e.line for e in events if isinstance(e, ev.LineSent)]
    acked = [e.line for e in events if isinstance(e, ev.LineAcked)]
    assert sent == acked == numbers
    where = {(type(e), e.line): i for i, e in enumerate(events) if isinstance(e, (ev.LineSent, ev.LineAcked))}
    assert all(where[(ev.LineSent, n)] < where[(ev.LineAcked, n)] for n in numbers)

def test_listeners_are_called_in_order():
    calls = []
    emit = ev.emit_to([lambda e: calls.append(("a", e.line)), lambda e: calls.append(("b", e.line))])
    emit(ev.LineAcked("x.gcode", 3))
    assert calls == [("a", 3), ("b", 3)]
