"""Benchmark: how fast the interlocked cut reacts to the lid opening, on the emulators.

A zigzag job of 1 mm moves at 1200 mm/min is streamed to the GRBL emulator (5x real time) with the
Modbus station emulator watching the lid; the lid is opened mid-job, then closed and the cut
resumed. Reported, in wall-clock milliseconds of this machine: lid open to feed hold, lid open to
the laser-enable coil off (the requirement for both: at most 100 ms) and feed hold to the head
standing still (20 mm/s at 1000 mm/s^2 stops in 20 ms of machine time, 4 ms here). The tests check
that all of it happens, in order; the times depend on the machine and its load, so they are
measured here. Also the interlock watcher's poll rate over one second (asked: at least 10 Hz; it
is configured for 20).

    .venv/bin/python bench/interlock.py [--repeat 3]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fabricate.cutting import JobControl, cut_files  # noqa: E402
from sim.grbl_emulator import GrblEmulator  # noqa: E402
from sim.modbus_station import ModbusStationEmulator  # noqa: E402
from tests.fabricate.test_cutting import write_job  # noqa: E402
from tests.waiting import wait_until  # noqa: E402

LIMIT_MS = 100.0


def one_run(folder: Path) -> dict:
    """Open the lid mid-job once; the three delays in ms."""
    job = folder / "sheet_01.gcode"
    write_job(job, 240)
    station = ModbusStationEmulator(time_scale=20.0)
    controller = GrblEmulator(time_scale=5.0, settings={32: 1})
    station.start()
    controller.start_socket()
    try:
        control = JobControl()
        out = {}
        thread = threading.Thread(target=lambda: out.update(result=cut_files(
            [job], port=controller.url, io=station.address, control=control)), daemon=True)
        thread.start()
        if not wait_until(lambda: len(controller.executed_lines("motion")) > 30, 10):
            raise RuntimeError("the cut did not start")
        t_open = time.monotonic()
        station.open_lid()
        wait_until(lambda: any(e == "hold complete" and t >= t_open for t, e in controller.events), 2.0)
        t_hold = next(t for t, e in controller.events if e == "hold" and t >= t_open)
        t_stopped = next(t for t, e in controller.events if e == "hold complete" and t >= t_hold)
        t_laser = next(t for t, v in station.coil_changes("laser_enable", t_open) if not v)
        station.close_lid()
        time.sleep(0.2)
        control.resume()
        thread.join(30)
        if "result" not in out:
            raise RuntimeError("the cut did not finish after the resume")
        return {"lid_to_hold_ms": round(1e3 * (t_hold - t_open), 1),
                "lid_to_laser_off_ms": round(1e3 * (t_laser - t_open), 1),
                "hold_to_stopped_ms": round(1e3 * (t_stopped - t_hold), 1)}
    finally:
        controller.close()
        station.close()


def poll_rate_hz(seconds: float = 1.0) -> float:
    """How often the interlock watcher reads the station, per wall-clock second."""
    from fabricate.drivers.station_io import InterlockWatcher, StationIO

    station = ModbusStationEmulator(time_scale=20.0)
    station.start()
    try:
        with StationIO.open(station.address) as io:
            watcher = InterlockWatcher(io, poll_hz=20).start()
            try:
                n0, t0 = station.requests, time.monotonic()
                time.sleep(seconds)
                return (station.requests - n0) / (time.monotonic() - t0)
            finally:
                watcher.stop()
    finally:
        station.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    runs = []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            runs.append(one_run(Path(tmp)))
    worst = {k: max(r[k] for r in runs) for k in runs[0]}
    rate = poll_rate_hz()
    ok = worst["lid_to_hold_ms"] <= LIMIT_MS and worst["lid_to_laser_off_ms"] <= LIMIT_MS and rate >= 10
    print(json.dumps({"runs": runs, "worst": worst, "limit_ms": LIMIT_MS, "watcher_poll_hz": round(rate, 1),
                      "within_limit": ok}, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
