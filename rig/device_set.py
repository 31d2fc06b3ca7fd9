"""The devices of one job, as the station configuration names them: what the stages receive.

The station builds a :class:`DeviceSet` for each job and hands it to the stages; a stage asks it
for the devices it needs and never builds them itself. Simulated devices come from the ``"sim"``
backends of :mod:`rig.device_registry`; real ones are the URLs and hosts of the configuration.
"""
from __future__ import annotations

import contextlib
import dataclasses

from geometry.errors import InputError

from .config import SIM, StationConfig
from .device_registry import open_backend

#: Options of :func:`rig.scanning.scan_job` that shape the simulated rig itself.
SIM_SCAN_OPTIONS = ("camera_scale", "fit_mm", "optics", "turntable_error_deg")


@dataclasses.dataclass(frozen=True)
class CutDevices:
    """Where a cut streams to: the controller's pyserial URL and the station I/O (None: none)."""

    port: str | None
    io: str | None
    io_map: object = None  # fabricate.drivers.modbus_io.RegisterMap of the configuration; None: the default
    io_device_id: int = 1
    simulated: bool = False  # the controller is the emulator


class DeviceSet:
    """The devices of a job.

    Parameters
    ----------
    config : StationConfig
        The station configuration; with ``simulated`` its simulated twin is used.
    simulated : bool
        The job runs on the simulators (``--sim``).
    sim_time_scale : float
        How much faster than the wall clock an emulated laser runs.
    """

    def __init__(self, config: StationConfig, *, simulated: bool, sim_time_scale: float = 50.0):
        self.config = config.simulated() if simulated else config
        self.simulated = bool(simulated)
        self.sim_time_scale = float(sim_time_scale)

    def calibration_bench(self):
        """The bench that captures and calibrates the board (only the simulated rig has one)."""
        if not self.simulated:
            raise InputError("calibrating real devices is `rig calibrate --captures ...`",
                             hint="run it, then name the file in the station configuration")
        return open_backend("calibration_bench", SIM)

    def scan_devices(self, mesh_path, *, calibration, rng, **options) -> dict:
        """The devices of a scan, as keyword arguments of :func:`rig.scanning.scan_job`.

        Simulated: the simulated rig around ``mesh_path`` (``devices=``). Real: the station
        configuration the scan opens the camera, projector and turntable from (``config_path=``).
        """
        if not self.simulated:
            return {"config_path": self.config.path}
        shape = {k: options[k] for k in SIM_SCAN_OPTIONS if k in options}
        return {"devices": open_backend("scan", SIM, mesh_path=mesh_path, calibration=calibration,
                                        rng=rng, **shape)}

    @contextlib.contextmanager
    def cut_devices(self, *, port=None, io=None):
        """The controller and station I/O of a cut (``port``, ``io``: given by the job; ``"sim"``
        or None: the configuration's). Simulated, the emulators run while inside."""
        port = None if port == SIM else port  # `--port sim`: the emulator, as without --port
        io = None if io == SIM else io
        from fabricate.drivers.modbus_io import RegisterMap

        devices = self.config.devices
        io_map = RegisterMap.from_mapping(self.config.io_map, path=self.config.path)
        if self.simulated and (port is None or io is None):
            with open_backend("cut", SIM, time_scale=self.sim_time_scale, grbl=port is None,
                              io=io is None) as (sim_port, sim_io):
                if sim_port is not None:  # the emulated controller goes with the emulated station
                    yield CutDevices(sim_port, io or sim_io, simulated=True)
                else:
                    yield CutDevices(port, io or sim_io, io_map, devices.modbus_device_id)
            return
        if port is None:
            port, io = devices.grbl_port, io or devices.modbus_host
        yield CutDevices(port, io, io_map, devices.modbus_device_id)
