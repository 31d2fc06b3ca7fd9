"""The station's own devices, registered as the ``"station"`` backends of :mod:`rig.device_registry`.

The camera, the projector window and the Modbus turntable that the station configuration names
(``[devices]``), opened by their drivers in :mod:`fabricate.drivers`, each handed its transport (a
device index, file or sequence; a display; a Modbus host and port). Beside the simulators'
``"sim"`` backends, this is the one place where a real scanner is built.
"""
from __future__ import annotations

from .device_registry import register
from .devices import ScanDevices


class _OwnedTurntable:
    """The station's Modbus turntable together with the link opened for it."""

    def __init__(self, table, link):
        self._table, self._link = table, link

    @property
    def angle(self) -> float:
        return self._table.angle

    def move_to(self, angle: float) -> None:
        self._table.move_to(angle)

    def close(self) -> None:
        self._table.close()
        self._link.close()


def open_station_scanner(*, config_path=None, projector_size, turntable: bool, settle_s: float = 0.15) -> ScanDevices:
    """Camera, projector and (when ``turntable``) turntable named by the station configuration.

    Parameters
    ----------
    config_path : str or os.PathLike, optional
        The station configuration (default: the one :func:`rig.config.load_config` finds).
    projector_size : (int, int)
        The calibrated projector size, which the projector window opens at.
    turntable : bool
        Open the Modbus turntable (a scan of several views).
    settle_s : float
        Seconds the projector waits after each image.

    Returns
    -------
    ScanDevices
        Whoever asked closes its devices; on an error here, those already opened are closed.
    """
    from fabricate.drivers import open_camera, open_projector

    from .config import load_config

    config = load_config(config_path)
    opened = []
    try:
        opened.append(open_camera(config.devices.camera))
        opened.append(open_projector(config.devices.projector_display, size=tuple(projector_size),
                                     settle_s=settle_s))
        table = None
        if turntable:
            from fabricate.drivers.modbus_io import ModbusLink
            from fabricate.drivers.station_io import ModbusTurntable

            link = ModbusLink.from_spec(config.devices.modbus_host, device_id=config.devices.modbus_device_id)
            table = _OwnedTurntable(ModbusTurntable(link), link)
            opened.append(table)
    except BaseException:
        for device in opened:
            device.close()
        raise
    return ScanDevices(camera=opened[0], projector=opened[1], turntable=table)


register("scan", "station", open_station_scanner)
