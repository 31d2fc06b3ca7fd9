"""The simulators, registered as the ``"sim"`` backends of :mod:`rig.device_registry`.

``rig`` names this module by a string (``PROVIDERS["sim"]``) and imports it when a simulated
device is first asked for; importing it registers every simulated backend. Each factory imports
its simulator when called, so asking for the cutting bench does not load the renderer.
"""
from __future__ import annotations

from rig.device_registry import register


def _scan(**options):
    from sim.scan_rig import open_scan_rig

    return open_scan_rig(**options)


class _CalibrationBench:
    """Renders the calibration board in the simulated rig and calibrates from it."""

    def calibrate(self, out_path=None, **options) -> dict:
        from sim.calibration_bench import calibrate_sim

        return calibrate_sim(out_path, **options)


def _cut(**options):
    from sim.cut_bench import cut_emulators

    return cut_emulators(**options)


def _sample(*, name: str):
    from sim.samples import sample_object

    return sample_object(name)


register("scan", "sim", _scan)
register("calibration_bench", "sim", _CalibrationBench)
register("cut", "sim", _cut)
register("sample_object", "sim", _sample)
