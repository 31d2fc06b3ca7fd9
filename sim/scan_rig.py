"""The simulated scanner: camera, projector and turntable around an object built from a mesh.

:func:`open_scan_rig` is the ``"scan"`` backend called ``"sim"`` (:mod:`sim.devices`): the station
and ``rig scan --sim`` get it through :mod:`rig.device_registry` and hand it to
:func:`rig.scanning.scan_job`.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from geometry.errors import InputError
from rig.devices import ScanDevices
from rig.scanning import _true_sim_rig, load_rig, placement


def load_object(mesh_path):
    """The object to simulate: a mesh file, or ``sample:NAME`` (see :mod:`sim.samples`)."""
    from sim.samples import SAMPLE_NAMES, sample_object

    if mesh_path is None:
        raise InputError("the simulated scan needs an object mesh",
                         hint=f"give --object MESH (a .ply/.obj/.off/.stl file) or sample:{SAMPLE_NAMES[0]}")
    text = str(mesh_path)
    if text.startswith("sample:"):
        return sample_object(text.split(":", 1)[1])
    path = Path(text)
    if not path.exists() and text in SAMPLE_NAMES:
        return sample_object(text)
    from geometry.mesh_io import read_mesh

    return read_mesh(path)


def open_scan_rig(*, mesh_path, calibration=None, camera_scale: float | None = None,
                  fit_mm: float | None = None, optics=None, turntable_error_deg: float = 0.0,
                  rng=None) -> ScanDevices:
    """The simulated rig scanning the object ``mesh_path``.

    Parameters
    ----------
    mesh_path : str or os.PathLike
        A mesh file, or ``sample:ring`` / ``sample:vase`` / ``sample:dome``.
    calibration : path, dict or RigGeometry, optional
        The calibration to triangulate with; None: the simulator's truth (a perfect calibration).
    camera_scale : float, optional
        Shrink the simulated camera image; a given calibration is scaled with it.
    fit_mm : float, optional
        Scale the object so that its longest side is this many mm.
    optics : sim.structured_light_sim.SimOptics, optional
    turntable_error_deg : float
        Standard deviation of the turntable's positioning error.
    rng : numpy.random.Generator, optional
        Noise of the camera and the turntable.
    """
    from sim.structured_light_sim import SimCamera, SimOptics, SimProjector, StructuredLightSim
    from sim.turntable_sim import SimTurntable

    rng = np.random.default_rng() if rng is None else rng
    V, F = load_object(mesh_path)
    T_tt_obj, scale = placement(V, fit_mm=fit_mm, mesh_path=mesh_path)
    cal_rig = None if calibration is None else load_rig(calibration)
    if cal_rig is not None and camera_scale:
        cal_rig = cal_rig.scaled(camera_scale)
    true_rig = _true_sim_rig(cal_rig, None if cal_rig is not None else camera_scale)
    optics = optics or SimOptics()
    # The simulator holds the object in its own (scaled) frame and places it by translation only.
    T_place = np.eye(4)
    T_place[:3, 3] = T_tt_obj[:3, 3]
    world = StructuredLightSim(V * scale, F, true_rig, optics, turntable_from_object=T_place)
    projector = SimProjector(true_rig.projector.size)
    turntable = SimTurntable(angle_error_rad=math.radians(turntable_error_deg), rng=rng)
    camera = SimCamera(world, projector, turntable, rng=rng)
    name = "simulator truth" if calibration is None else str(calibration) \
        if isinstance(calibration, (str, Path)) else "given"
    return ScanDevices(camera, projector, turntable, rig=true_rig if cal_rig is None else cal_rig,
                       calibration_name=name, world=world, turntable_from_object=T_place,
                       object_scale=scale)
