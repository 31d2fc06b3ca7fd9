"""The simulated cutting bench: an emulated GRBL laser and the Modbus station I/O, on local ports.

:func:`cut_emulators` is the ``"cut"`` backend called ``"sim"`` (:mod:`sim.devices`), the one
place where a simulated cut gets its devices: the station's cut stage and ``rig cut --sim`` both.
"""
from __future__ import annotations

import contextlib

from sim.grbl_emulator import GrblEmulator
from sim.modbus_station import ModbusStationEmulator

#: The default sheet preset's bed (600 x 400 mm): the emulated machine's travel.
BED_MM = (600.0, 400.0)


@contextlib.contextmanager
def cut_emulators(*, time_scale: float = 50.0, grbl: bool = True, io: bool = True, bed_mm=BED_MM):
    """Start the emulators of a simulated cut; yield ``(port, io)`` and stop them on leaving.

    Parameters
    ----------
    time_scale : float
        Machine time runs this many times faster than the wall clock.
    grbl : bool
        Start the GRBL emulator (``port`` is its ``socket://`` URL; None without it).
    io : bool
        Start the Modbus station (``io`` is its ``HOST:PORT``; None without it).
    bed_mm : (float, float)
        The machine's travel ($130, $131), in laser mode ($32=1) with S1000 full power ($30).
    """
    station = ModbusStationEmulator(time_scale=time_scale) if io else None
    emulator = None
    try:
        io_url = station.start() if station is not None else None
        port = None
        if grbl:
            emulator = GrblEmulator(time_scale=time_scale,
                                    settings={30: 1000, 32: 1, 130: float(bed_mm[0]), 131: float(bed_mm[1])})
            port = emulator.start_socket()
        yield port, io_url
    finally:
        if emulator is not None:
            emulator.close()
        if station is not None:
            station.close()
