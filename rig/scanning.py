"""The scan stage: turntable views captured with phase shifting, decoded, triangulated, on disk.

For each of ``views`` turntable angles ``2 pi k / views``, the job folder gets::

    views/NN/cloud.ply   points (mm) with normals (facing the camera) and grey colour, object frame
    views/NN/maps.npz    decoded maps (h, w): column (and row) in projector pixels, NaN where not
                         valid; valid; mean (texture); modulation; quality (modulation / noise)
    views/NN/pose.json   the pose used: angle_rad, angle_deg, R_obj_from_cam, t_obj_from_cam
                         (X_obj = R X_cam + t), R_cam_from_turntable, t_cam_from_turntable,
                         T_turntable_from_object (4x4), camera_center_obj, projector_center_obj
    scan.json            the summary this function returns: per view ("views": points,
                         valid_fraction, phase_noise_rad, noise_sigma, unwrap_failures (pixels whose
                         frequency levels disagreed; masked out), saturated_pixels, rejected points by
                         reason, depth_axis (which projector axis carried the depth: carried_by
                         "column", "row" or "both", each axis's weight, the median mm of depth one
                         projector pixel of each axis stands for, the median predicted depth spread),
                         timings_s, and with the simulator truth_rms_mm), plus the sequence, the
                         measured gamma, totals and timings_s

The object's frame is the turntable frame (:mod:`rig.camera_model`). With the simulator it is the
object mesh's own coordinates (times ``object_scale`` when the mesh is fitted to a size), so a
cloud can be compared with the mesh directly.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from geometry.errors import DeviceError, InputError
from geometry.files import atomic_path, atomic_write_json

from .camera_model import RigGeometry, default_rig
from .devices import capture_sequence
from .patterns import GAMMA_LEVELS, PhaseShiftSequence, default_periods, fit_gamma, gamma_patterns, phase_patterns
from .image_stack import as_image_stack
from .phase_decode import PhaseMaps, decode_phase, full_scale_of
from .triangulate import triangulate

#: Where the default rig aims: the object's bounding-box centre sits this high above the table.
AIM_HEIGHT_MM = 60.0
#: The default rig's field of view at the object is about 233 x 186 mm.
MAX_OBJECT_MM = 200.0


def load_rig(calibration) -> RigGeometry:
    """A RigGeometry from a calibration: a path to calibration.json, its dict, or a RigGeometry."""
    if isinstance(calibration, RigGeometry):
        return calibration
    if isinstance(calibration, dict):
        return RigGeometry.from_json(calibration)
    if isinstance(calibration, (str, Path)):
        from .calibration import load_calibration

        return load_calibration(calibration)
    raise InputError(f"calibration must be a calibration.json path, its contents or a RigGeometry, "
                     f"not {type(calibration).__name__}")


def placement(V, *, fit_mm: float | None = None, mesh_path=None):
    """The similarity putting a mesh on the turntable: scaled to ``fit_mm`` (longest side) if given,
    its bounding-box centre on the axis at :data:`AIM_HEIGHT_MM` above the table.

    Returns
    -------
    T_turntable_from_mesh : (4, 4) float
    scale : float
    """
    lo, hi = V.min(axis=0), V.max(axis=0)
    extent = float((hi - lo).max())
    if not extent > 0:
        raise InputError("the object mesh is degenerate (zero size)", path=mesh_path)
    scale = 1.0 if fit_mm is None else float(fit_mm) / extent
    size = extent * scale
    if size > MAX_OBJECT_MM or size < 5.0:
        raise InputError(f"the object is {size:.4g} mm across; the simulated rig sees objects of 5 to "
                         f"{MAX_OBJECT_MM:g} mm at 400 mm", path=mesh_path,
                         hint="give the mesh in millimetres, or fit it with --fit MM (e.g. --fit 150)")
    centre = (lo + hi) / 2 * scale
    T = np.eye(4)
    T[:3, :3] *= scale
    T[:3, 3] = -centre + np.array([0.0, 0.0, AIM_HEIGHT_MM])
    return T, scale


def _true_sim_rig(cal_rig: RigGeometry | None, camera_scale: float | None) -> RigGeometry:
    truth = default_rig()
    if cal_rig is None:
        return truth.scaled(camera_scale) if camera_scale else truth
    w, h = cal_rig.camera.size
    factor = w / truth.camera.width
    if cal_rig.projector.size != truth.projector.size or round(truth.camera.height * factor) != h:
        raise InputError(f"the calibration is for a {w}x{h} camera and a {cal_rig.projector.width}x"
                         f"{cal_rig.projector.height} projector, not the simulated rig "
                         f"({truth.camera.width}x{truth.camera.height} or scaled, {truth.projector.width}x"
                         f"{truth.projector.height})", hint="calibrate the simulated rig (rig calibrate --sim)")
    return truth.scaled(factor) if factor != 1 else truth


def measure_gamma(camera, projector, *, levels=GAMMA_LEVELS) -> float:
    """Show uniform grey frames and fit the projector's gamma from what the camera sees."""
    frames = capture_sequence(camera, projector, gamma_patterns(projector.size, levels))
    return fit_gamma(frames, levels, full_scale=getattr(camera, "full_scale", None))


def graycode_maps(images, projector_size, *, full_scale=None, subpixel: bool = True, rows: bool = True) -> PhaseMaps:
    """Decode an OpenCV-layout Gray-code capture (:mod:`rig.graycode`) into :class:`PhaseMaps`, so
    that recorded Gray-code datasets triangulate like phase captures.

    Parameters
    ----------
    images : (n, h, w) array or sequence of (h, w) arrays
    projector_size : (int, int)
    full_scale : float, optional
        Saturation level (default: the integer type's maximum).
    subpixel : bool
        Columns and rows from the pattern/inverse crossings of each axis's own bits
        (:func:`rig.graycode.subpixel_codes`) rather than whole projector pixels (their centres,
        about 0.29 px of quantisation: a staircase in depth). A pixel with one weak bit whose
        neighbours say which way it reads is decoded too.
    rows : bool
        Whether the capture holds the row bits (OpenCV's full layout); without, columns only.

    Returns
    -------
    PhaseMaps
        ``valid``: decoded on every axis of the sequence, lit, inside the projector. ``coord_std`` /
        ``row_std`` and ``stats["column_quantum"]`` / ``stats["row_quantum"]`` per axis (0 for
        sub-pixel, 1 for whole-pixel codes).
    """
    from .graycode import (COLUMNS_ORDER_HINT, ORDER_HINT, GrayCodeLayout, decode_graycode, subpixel_codes,
                           sum_noise_model)

    layout = GrayCodeLayout(*projector_size)
    n_images = layout.n_images if rows else 2 * layout.n_col_bits + 2
    stack = as_image_stack(images, n_images, what="Gray-code sequence" + ("" if rows else " (columns only)"),
                           order_hint=ORDER_HINT if rows else COLUMNS_ORDER_HINT)
    # Decode over the code's whole range (2^bits), not just the projector's, so that columns beyond
    # the calibrated projector are seen (and refused by the scan) rather than silently dropped.
    full_range = (1 << layout.n_col_bits, 1 << layout.n_row_bits)
    gray = decode_graycode(stack, full_range, rows=rows)
    pw, ph = (int(v) for v in projector_size)
    if full_scale is None:
        full_scale = full_scale_of(stack.dtype)
    white = stack[n_images - 2].astype(np.float32)
    saturated = (white >= full_scale) if full_scale is not None else np.zeros(white.shape, bool)
    h, w = gray.valid.shape
    quantum = 0.0 if subpixel else 1.0
    if subpixel:
        n_pairs = layout.n_col_bits + (layout.n_row_bits if rows else 0)
        noise = sum_noise_model(stack, n_pairs, np.flatnonzero(gray.lit & (gray.contrast > 0)))
        axes = [subpixel_codes(stack, gray, full_range, "columns", noise_model=noise)]
        if rows:
            axes.append(subpixel_codes(stack, gray, full_range, "rows", noise_model=noise))
        decoded = axes[0].decoded if not rows else axes[0].decoded & axes[1].decoded
        values = [a.value for a in axes]
        stds = [a.std for a in axes]
        interpolated = [a.interpolated for a in axes]
    else:
        decoded = gray.code_ok & gray.lit
        values = [gray.column.astype(np.float64)] + ([gray.row.astype(np.float64)] if rows else [])
        stds = [np.full((h, w), 1 / np.sqrt(12), np.float32) for _ in values]
        interpolated = [np.zeros((h, w), bool)] * len(values)
    # A code past the projector (the crossing at its last boundary counts as inside).
    beyond = np.zeros((h, w), bool)
    for value, length in zip(values, (pw, ph)):
        beyond |= decoded & (value > length - 0.5)
    # A saturated white frame does not spoil a pattern/inverse comparison (lit against dark): such
    # pixels are counted, not dropped.
    valid = decoded & ~beyond
    n_valid = int(valid.sum())
    invalid = ~valid
    for value, std in zip(values, stds):  # arrays of this call's own: masked in place
        value[invalid] = np.nan
        std[invalid] = np.inf
    column, coord_std = values[0], stds[0]
    row, row_std = (values[1], stds[1]) if rows else (None, None)
    contrast = np.where(np.isfinite(gray.contrast), gray.contrast, 0).astype(np.float32)
    stats = {"pixels": h * w, "valid_pixels": n_valid, "valid_fraction": n_valid / (h * w), "unwrap_failures": 0,
             "unwrap_failure_fraction": 0.0, "saturated_pixels": int((saturated & gray.lit).sum()),
             "axes": ["columns", "rows"] if rows else ["columns"], "column_quantum": quantum,
             "out_of_range_pixels": int(beyond.sum()),
             "subpixel_fraction": float((interpolated[0] & valid).sum() / max(n_valid, 1)),
             "sequence": f"Gray code ({n_images} images, OpenCV layout{'' if rows else ', columns only'})"}
    if rows:
        stats["row_quantum"] = quantum
        stats["row_subpixel_fraction"] = float((interpolated[1] & valid).sum() / max(n_valid, 1))
    return PhaseMaps(
        column=column, row=row, valid=valid,
        mean=white, modulation=contrast, quality=np.where(valid, contrast, 0).astype(np.float32),
        coord_std=coord_std,
        masks={"shadow": ~gray.lit, "low_modulation": gray.lit & ~decoded, "saturated": saturated & gray.lit,
               "unwrap_failure": np.zeros((h, w), bool), "out_of_range": beyond},
        wrapped={}, level_modulation={}, noise_sigma=float("nan"), phase_noise=float("nan"), noise_model=(0.0, 0.0),
        stats=stats, row_std=row_std)


class RecordingCamera:
    """A camera that also writes every frame it captures as ``folder/frame_NNNN.png`` (16-bit PNG
    for 16-bit cameras), in capture order: a recording that ``rig scan --captures`` replays."""

    def __init__(self, camera, folder):
        self.camera = camera
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.count = 0

    @property
    def size(self) -> tuple:
        return self.camera.size

    @property
    def full_scale(self):
        return getattr(self.camera, "full_scale", None)

    @property
    def turntable(self):
        return getattr(self.camera, "turntable", None)

    def set_exposure(self, exposure_ms: float) -> None:
        self.camera.set_exposure(exposure_ms)

    def capture(self):
        import cv2

        frame = self.camera.capture()
        with atomic_path(self.folder / f"frame_{self.count:04d}.png") as tmp:
            if not cv2.imwrite(str(tmp), frame):
                raise DeviceError(f"could not write {tmp.name}", path=self.folder)
        self.count += 1
        return frame

    def close(self) -> None:
        self.camera.close()


def _unpack_devices(devices):
    if hasattr(devices, "camera") and hasattr(devices, "projector"):
        return devices.camera, devices.projector, getattr(devices, "turntable", None)
    if isinstance(devices, dict):
        return devices.get("camera"), devices.get("projector"), devices.get("turntable")
    try:
        camera, projector, turntable = devices
    except (TypeError, ValueError):
        raise InputError("devices must be a dict with camera, projector and turntable, or a 3-tuple") from None
    return camera, projector, turntable


#: The sequences a scan can project or a recording can hold (``rig scan --sequence``).
SEQUENCES = ("phase", "phase-rows", "graycode", "graycode-columns", "slmaster")
#: Those of them that are our phase shifting (gamma pre-corrected, exposures fused): "phase" has
#: vertical fringes (columns; with ``rows`` both ways), "phase-rows" horizontal ones only (rows),
#: for a rig whose projector sits above or below the camera.
PHASE_SEQUENCES = ("phase", "phase-rows")


class _Sequence:
    """What one view's capture holds and how to decode it."""

    def __init__(self, name, projector_size, *, steps=None, rows=False, gamma=1.0, cycles=32):
        self.name = name
        self.projector_size = (int(projector_size[0]), int(projector_size[1]))
        pw, ph = self.projector_size
        self.phase = None
        self.layout = None
        if name in PHASE_SEQUENCES:
            with_rows = rows or name == "phase-rows"
            self.phase = PhaseShiftSequence((pw, ph), steps=4 if steps is None else steps,
                                            column_periods=default_periods(pw) if name == "phase" else (),
                                            row_periods=default_periods(ph, finest=16.0) if with_rows else (),
                                            gamma=gamma)
            self.images = phase_patterns(self.phase)
        elif name in ("graycode", "graycode-columns"):
            from .graycode import graycode_patterns

            self.images = graycode_patterns((pw, ph))
            if name == "graycode-columns":
                from .graycode import GrayCodeLayout

                n = 2 * GrayCodeLayout(pw, ph).n_col_bits
                self.images = np.concatenate([self.images[:n], self.images[-2:]])
        elif name == "slmaster":
            from .slmaster import SinusCompleGrayCode, slmaster_patterns

            self.layout = SinusCompleGrayCode(pw, ph, shifts=12 if steps is None else steps, cycles=cycles)
            self.images = slmaster_patterns(self.layout)
        else:
            raise InputError(f"unknown sequence {name!r}", hint=f"use one of {', '.join(SEQUENCES)}")

    @property
    def count(self) -> int:
        return len(self.images)

    def to_json(self) -> dict:
        if self.phase is not None:
            return self.phase.to_json()
        if self.layout is not None:
            return {"slmaster": self.layout.describe(), "shifts": self.layout.shifts, "cycles": self.layout.cycles,
                    "period_px": self.layout.period}
        return {"graycode": "OpenCV GrayCodePattern layout" + (", columns only" if self.name == "graycode-columns"
                                                               else "")}

    def decode(self, captures, exposures, full_scale):
        if self.name in ("graycode", "graycode-columns"):
            return graycode_maps(captures[0], self.projector_size, full_scale=full_scale,
                                 rows=self.name == "graycode")
        if self.name == "slmaster":
            from .slmaster import decode_slmaster

            return decode_slmaster(captures[0], self.layout, full_scale=full_scale)
        if len(captures) > 1:
            from .exposure_fusion import fuse_exposures

            fs = full_scale or full_scale_of(captures[0].dtype) or 255.0
            fused, _, saturated = fuse_exposures(captures, self.phase, exposures=exposures, full_scale=fs)
            return decode_phase(fused, self.phase, full_scale=None, saturated=saturated,
                                shadow_modulation=0.01 * fs, min_modulation=0.025 * fs)
        return decode_phase(captures[0], self.phase, full_scale=full_scale)


def _recorded_frames(recording, sequence_name, views, per_view, rig, calibration_name):
    """The recording's frames, checked against the sequence and the calibration: ``(frames, gamma
    frames or None)``."""
    from .recording import read_recording, recording_files

    files = recording_files(recording)
    n = len(files)
    gamma_frames = len(GAMMA_LEVELS) if sequence_name in PHASE_SEQUENCES else 0
    if n == views * per_view:
        with_gamma = False
    elif gamma_frames and n == gamma_frames + views * per_view:
        with_gamma = True
    else:
        what = f"{views} view{'s' if views > 1 else ''} of the {sequence_name} sequence hold {views * per_view} images"
        if gamma_frames:
            what += f" ({gamma_frames + views * per_view} with the {gamma_frames} gamma frames first)"
        hint = {"graycode": "OpenCV's layout: pattern and inverse per bit, columns then rows, then white and black; "
                            "a columns-only recording is --sequence graycode-columns",
                "graycode-columns": "pattern and inverse per column bit, then white and black; with the row bits it "
                                    "is --sequence graycode",
                "slmaster": "SLMaster's order: the phase-shifted fringes, then the complementary Gray code "
                            "(set --steps and --cycles to the recording's)",
                "phase": "per axis, per level (coarse to fine), the phase steps",
                "phase-rows": "per level of the rows (coarse to fine), the phase steps"}[sequence_name]
        raise InputError(f"the recording has {n} images, but {what}", path=Path(str(recording)).parent,
                         hint=hint + "; and check --views and the calibration's projector size")
    frames = read_recording(files)
    w, h = rig.camera.size
    if frames.shape[1:] != (h, w):
        raise InputError(f"the recording's images are {frames.shape[2]}x{frames.shape[1]}, but the calibration's "
                         f"camera ({calibration_name}) is {w}x{h}", path=files[0],
                         hint="use the calibration made with this camera mode")
    if with_gamma:
        return frames[gamma_frames:], frames[:gamma_frames]
    return frames, None


def _check_columns_fit(maps, rig, calibration_name, sequence_name):
    """A calibration whose projector is narrower than the columns the capture decodes to belongs to
    another projector: refuse it rather than clip the scan."""
    beyond = maps.masks.get("out_of_range")
    if sequence_name not in ("graycode", "graycode-columns") or beyond is None or not beyond.any():
        return
    share = float(beyond.sum() / max(int(beyond.sum() + maps.valid.sum()), 1))
    if share > 0.005:
        raise InputError(f"{100 * share:.1f}% of the decoded pixels lie beyond the calibration's "
                         f"{rig.projector.width}x{rig.projector.height}-pixel projector ({calibration_name}) "
                         f"(a {rig.projector.width}-pixel-wide projector cannot have made them)",
                         hint="use the calibration of the projector the capture was made with (its projector_size)")


def scan_job(job_dir, mesh_path=None, *, views: int = 8, calibration=None, sim: bool = True, rng=None,
             progress=None, devices=None, steps: int | None = None, rows: bool = False, gamma="auto",
             exposures=None, camera_scale: float | None = None, fit_mm: float | None = None,
             optics=None, turntable_error_deg: float = 0.0, save_maps: bool = True, config_path=None,
             settle_s: float = 0.15, patterns: str = "phase", save_captures=None,
             triangulation: str = "plane", recording=None, cycles: int = 32) -> dict:
    """Scan an object into per-view point clouds: on the turntable, or one view, or a recording.

    Parameters
    ----------
    job_dir : str or os.PathLike
        Job folder; ``views/`` and ``scan.json`` are written into it.
    mesh_path : str or os.PathLike, optional
        With ``sim``: the object to simulate (a mesh file, or ``sample:ring`` / ``sample:vase`` /
        ``sample:dome``). Ignored for real scans.
    views : int
        Turntable positions, evenly spaced over a full turn (or views of a recording).
    calibration : str, os.PathLike, dict or RigGeometry, optional
        The rig's calibration. Required for real scans and recordings; with ``sim`` None means
        "the simulator's true geometry" (a perfect calibration). A calibration without a turntable
        axis scans in the camera frame.
    sim : bool
        Use the simulated camera, projector and turntable.
    rng : numpy.random.Generator, optional
        Randomness of the simulator (noise, turntable error).
    progress : callable, optional
        ``progress(fraction, message)``.
    devices : dict, tuple or rig.devices.ScanDevices, optional
        With ``sim``: the simulated rig (:class:`~rig.devices.ScanDevices`) the station built with
        its device factory; without it the factory is asked here, from the arguments below.
        Real devices ``{"camera", "projector", "turntable"}`` handed in by the station; without them
        they are opened from the station configuration (``config_path``): the OpenCV camera, the
        projector window (at the calibrated size, ``settle_s`` after each image) and, for several
        views, the Modbus turntable of the station I/O.
    steps : int, optional
        Phase steps per level (N >= 3; default 4, or 12 for the SLMaster sequence).
    rows : bool
        Also capture and decode rows (for a consistency check of every point).
    gamma : float or "auto"
        The projector gamma the patterns are pre-corrected for; "auto" measures it first (9 grey
        frames at the first turntable position). A recording without those frames needs none: the
        decoder measures what is left of the projector's non-linearity from the fringes themselves.
    exposures : sequence of float, optional
        Exposure times (ms) to capture each view at and fuse per pixel; default one exposure.
    camera_scale : float, optional
        With ``sim``: shrink the simulated camera image (fast tests); a given calibration is scaled
        with it (as for a binned camera mode).
    fit_mm : float, optional
        With ``sim``: scale the object so that its longest side is this many mm.
    optics : sim.structured_light_sim.SimOptics, optional
        With ``sim``: the simulated radiometry and sensor.
    turntable_error_deg : float
        With ``sim``: standard deviation of the turntable's positioning error.
    save_maps : bool
        Write ``maps.npz`` for each view.
    save_captures : str or os.PathLike, optional
        Also write every captured frame, in order, as ``save_captures/frame_NNNN.png`` (replay them
        with ``rig scan --captures 'DIR/frame_%04d.png'``).
    triangulation : {"plane", "ray"}
        Camera ray against the projector column's surface (default; decoded rows, if any, only
        check each point), or the midpoint of the camera and projector rays (needs rows).
    patterns : str
        The sequence (one of :data:`SEQUENCES`): "phase", multi-frequency phase shifting (accurate,
        ours; vertical fringes, with ``rows`` horizontal ones too); "phase-rows", the same with
        horizontal fringes only (a projector above or below the camera); "graycode", OpenCV's complementary Gray code with rows; "graycode-columns", the same
        without rows; "slmaster", SLMaster's SinusCompleGrayCode (``steps`` shifts, ``cycles``
        periods over the projector's width).
    recording : str or os.PathLike, optional
        Decode the images of a recording (see :mod:`rig.recording`) instead of capturing: ``views``
        times the sequence's images, in its order (for "phase" and "phase-rows", optionally after the
        gamma frames).
    cycles : int
        Fringe periods of the SLMaster sequence.

    Returns
    -------
    dict
        The summary written to ``scan.json``. Its ``frame`` is "camera" when the rig has no
        turntable axis, the scan has one view, or it is a recording of one view: the clouds are in
        the camera frame (``rig mesh`` then registers views to each other by their shapes alone).
    """
    t_start = time.perf_counter()
    if isinstance(views, bool) or not isinstance(views, (int, np.integer)) or not 1 <= int(views) <= 360:
        raise InputError(f"views must be a whole number from 1 to 360, got {views!r}")
    views = int(views)
    job_dir = Path(job_dir)
    rng = np.random.default_rng() if rng is None else rng
    progress = progress or (lambda fraction, message="": None)
    exposures = [None] if not exposures else [float(e) for e in exposures]
    if any(e is not None and not e > 0 for e in exposures):
        raise InputError(f"exposures must be positive milliseconds, got {exposures}")
    if patterns not in SEQUENCES:
        raise InputError(f"the sequence must be one of {', '.join(SEQUENCES)}, got {patterns!r}")
    if triangulation not in ("plane", "ray"):
        raise InputError(f"triangulation must be 'plane' or 'ray', got {triangulation!r}")
    has_rows = (rows or patterns == "phase-rows") if patterns in PHASE_SEQUENCES else patterns == "graycode"
    if triangulation == "ray" and (not has_rows or patterns == "phase-rows"):
        raise InputError("triangulating by rays needs rows and columns",
                         hint="add rows=True (--rows) to the phase sequence, or use a sequence with both")
    if patterns not in PHASE_SEQUENCES and len(exposures) > 1:
        raise InputError("exposure fusion is for phase shifting; scan other sequences at one exposure")
    if recording is not None and (sim or devices is not None):
        raise InputError("a recording replaces the devices: give no simulator and no devices with it")

    owned = []  # devices this call opened and must close
    sim_world = None
    T_tt_obj = np.eye(4)
    scale = 1.0
    camera = projector = turntable = None
    if sim:
        if devices is None:  # the simulated rig, from the device factory (rig.device_registry)
            from .device_registry import open_backend

            devices = open_backend("scan", "sim", mesh_path=mesh_path, calibration=calibration,
                                   camera_scale=camera_scale, fit_mm=fit_mm, optics=optics,
                                   turntable_error_deg=turntable_error_deg, rng=rng)
        camera, projector, turntable = devices.camera, devices.projector, devices.turntable
        rig, calibration_name, sim_world = devices.rig, devices.calibration_name, devices.world
        T_tt_obj, scale = devices.turntable_from_object, devices.object_scale
    else:
        if calibration is None:
            raise InputError("no calibration: a real scan needs the rig's calibration.json",
                             hint="run `rig calibrate` and name the file in [calibration] of the station configuration")
        rig = load_rig(calibration)
        calibration_name = str(calibration) if isinstance(calibration, (str, Path)) else "given"
        if recording is None:
            if devices is None:  # the station's own devices, from the device factory (rig.device_registry)
                from .device_registry import open_backend

                devices = open_backend("scan", "station", config_path=config_path,
                                       projector_size=tuple(rig.projector.size), turntable=views > 1, settle_s=settle_s)
                owned = [d for d in (devices.camera, devices.projector, devices.turntable) if d is not None]
            camera, projector, turntable = _unpack_devices(devices)
            if camera is None or projector is None:
                raise DeviceError("a real scan needs a camera and a projector")
            if turntable is None and views > 1:
                for d in owned:
                    d.close()
                raise DeviceError(f"{views} views need a turntable, and none was given",
                                  hint="let the station hand in its turntable (devices=...), or scan one view")
    # One view, or a rig that does not know its turntable: the clouds stay in the camera frame.
    camera_frame = views == 1 or not rig.has_turntable
    if save_captures is not None and camera is not None:
        camera = RecordingCamera(camera, save_captures)
    try:
        if camera is not None:
            if tuple(camera.size) != tuple(rig.camera.size):
                raise InputError(f"the camera gives {camera.size[0]}x{camera.size[1]} images but the calibration is "
                                 f"for {rig.camera.size[0]}x{rig.camera.size[1]}", hint="recalibrate for this camera mode")
            if tuple(projector.size) != tuple(rig.projector.size):
                raise InputError(f"the projector is {projector.size[0]}x{projector.size[1]} but the calibration is "
                                 f"for {rig.projector.size[0]}x{rig.projector.size[1]}")
        gamma_measured = None
        gamma_note = None
        if isinstance(gamma, str) and gamma != "auto":
            raise InputError(f"gamma must be a number or 'auto', got {gamma!r}")
        if not isinstance(gamma, str) and not float(gamma) > 0:
            raise InputError(f"gamma must be positive, got {gamma}")
        sequence = _Sequence(patterns, rig.projector.size, steps=steps, rows=rows,
                             gamma=1.0 if isinstance(gamma, str) else float(gamma), cycles=cycles)
        recorded = None
        if recording is not None:
            recorded, gamma_stack = _recorded_frames(recording, patterns, views, sequence.count, rig, calibration_name)
            if gamma == "auto":
                if gamma_stack is not None:
                    gamma = gamma_measured = fit_gamma(gamma_stack, GAMMA_LEVELS, full_scale=full_scale_of(gamma_stack.dtype))
                else:
                    gamma = _calibration_gamma(calibration)
                    gamma_note = ("from the calibration" if gamma is not None else
                                  "not recorded: the decoder measured the projector's non-linearity from the fringes")
        elif gamma == "auto" and patterns in PHASE_SEQUENCES:
            if turntable is not None:
                turntable.move_to(0.0)
            progress(0.0, "measuring the projector's gamma")
            gamma = gamma_measured = measure_gamma(camera, projector)
        if patterns in PHASE_SEQUENCES and gamma not in (None, "auto") and gamma != sequence.phase.gamma:
            sequence = _Sequence(patterns, rig.projector.size, steps=steps, rows=rows, gamma=float(gamma))
        per_view = sequence.count * len(exposures)
        summaries = []
        for k in range(views):
            angle = 2 * math.pi * k / views
            if recorded is not None:
                captures = [recorded[k * per_view:(k + 1) * per_view]]
                capture_s = 0.0
            else:
                captures, capture_s = _capture_view(k, angle, views, camera, projector, turntable, sequence,
                                                    exposures, progress)
            full_scale = getattr(camera, "full_scale", None) if camera is not None else None
            summaries.append(_scan_view(job_dir, k, angle, views, captures, capture_s, rig, sequence, exposures,
                                        full_scale, T_tt_obj, sim_world, camera, save_maps, progress, triangulation,
                                        camera_frame, calibration_name))
    finally:
        for d in owned:
            d.close()
    total_points = sum(v["points"] for v in summaries)
    summary = {
        "stage": "scan",
        "sim": bool(sim),
        "object": None if mesh_path is None else str(mesh_path),
        "object_scale": scale,
        "calibration": calibration_name,
        "recording": None if recording is None else str(recording),
        "units": "mm",
        "frame": "camera" if camera_frame else
        "object (turntable frame; with --sim the object mesh's coordinates times object_scale)",
        "patterns": patterns,
        "triangulation": triangulation,
        "sequence": sequence.to_json(),
        "images_per_view": sequence.count * len(exposures),
        "gamma": None if patterns not in PHASE_SEQUENCES else (gamma if not isinstance(gamma, str) else None),
        "gamma_measured": gamma_measured is not None,
        "gamma_note": gamma_note,
        "camera_size": list(rig.camera.size),
        "views": summaries,
        "points_total": total_points,
        "valid_fraction_mean": float(np.mean([v["valid_fraction"] for v in summaries])),
        "unwrap_failures_total": int(sum(v["unwrap_failures"] for v in summaries)),
        "timings_s": {"total": time.perf_counter() - t_start,
                      "capture": sum(v["timings_s"]["capture"] for v in summaries),
                      "decode": sum(v["timings_s"]["decode"] for v in summaries),
                      "triangulate": sum(v["timings_s"]["triangulate"] for v in summaries),
                      "write": sum(v["timings_s"]["write"] for v in summaries)},
    }
    if sim_world is not None:
        errs = [v["truth_rms_mm"] for v in summaries if v.get("truth_rms_mm") is not None]
        summary["truth_rms_mm"] = float(np.sqrt(np.mean(np.square(errs)))) if errs else None
    atomic_write_json(job_dir / "scan.json", summary)
    progress(1.0, f"{views} views, {total_points} points")
    return summary


def _calibration_gamma(calibration):
    """The projector gamma a calibration file records (``projector_gamma``), if any."""
    if isinstance(calibration, (str, Path)):
        from .calibration import read_calibration

        value = read_calibration(calibration).get("projector_gamma")
        return None if value is None else float(value)
    if isinstance(calibration, dict) and calibration.get("projector_gamma") is not None:
        return float(calibration["projector_gamma"])
    return None


def _capture_view(k, angle, views, camera, projector, turntable, sequence, exposures, progress):
    base = k / views
    step = 1.0 / views
    t0 = time.perf_counter()
    if turntable is not None:
        turntable.move_to(angle)
    captures = []
    for j, exposure in enumerate(exposures):
        if exposure is not None:
            camera.set_exposure(exposure)

        def sub(fraction, message, j=j):
            progress(base + step * 0.7 * (j + fraction) / len(exposures), f"view {k + 1}/{views}: {message}")

        captures.append(capture_sequence(camera, projector, sequence.images, progress=sub))
    return captures, time.perf_counter() - t0


def _scan_view(job_dir, k, angle, views, captures, capture_s, rig, sequence, exposures, full_scale, T_tt_obj,
               sim_world, camera, save_maps, progress, triangulation, camera_frame, calibration_name):
    from geometry.mesh_io import write_ply

    from .scan_quality import pixel_reasons, reason_counts, write_quality_image

    base = k / views
    step = 1.0 / views
    timings = {"capture": capture_s}
    t0 = time.perf_counter()
    maps = sequence.decode(captures, exposures, full_scale)
    _check_columns_fit(maps, rig, calibration_name, sequence.name)
    timings["decode"] = time.perf_counter() - t0
    progress(base + step * 0.8, f"view {k + 1}/{views}: decoded")

    t0 = time.perf_counter()
    cloud_cam = triangulate(maps, rig, method=triangulation)
    if camera_frame:
        R_obj_cam, t_obj_cam = np.eye(3), np.zeros(3)
    else:
        R_ct, t_ct = rig.cam_from_turntable(angle)
        # object frame: X_obj = T_obj_tt (R_ct^T (X_cam - t_ct))
        R_tt_obj, t_tt_obj = T_tt_obj[:3, :3], T_tt_obj[:3, 3]
        R_obj_cam = np.linalg.inv(R_tt_obj) @ R_ct.T
        t_obj_cam = -R_obj_cam @ t_ct - np.linalg.inv(R_tt_obj) @ t_tt_obj
    cloud = cloud_cam.transformed(R_obj_cam, t_obj_cam)
    timings["triangulate"] = time.perf_counter() - t0

    truth_rms = None
    if sim_world is not None and len(cloud_cam):
        tt = getattr(camera, "turntable", None)
        truth = sim_world.truth(tt.true_angle if tt is not None else angle)
        P_true = truth.points_cam[cloud_cam.pixels[:, 0], cloud_cam.pixels[:, 1]]
        d = np.linalg.norm(cloud_cam.points - P_true, axis=1)
        truth_rms = float(np.sqrt(np.nanmean(d ** 2)))

    t0 = time.perf_counter()
    view_dir = job_dir / "views" / f"{k:02d}"
    view_dir.mkdir(parents=True, exist_ok=True)
    write_ply(view_dir / "cloud.ply", cloud.points, np.zeros((0, 3), np.int64), vertex_colors=cloud.colors,
              normals=cloud.normals)
    reasons = pixel_reasons(maps, cloud_cam)
    write_quality_image(view_dir / "quality.png", reasons, maps.mean)
    if save_maps:
        arrays = {"column": maps.column.astype(np.float32), "valid": maps.valid, "mean": maps.mean,
                  "modulation": maps.modulation, "quality": maps.quality, "reason": reasons}
        if maps.row is not None:
            arrays["row"] = maps.row.astype(np.float32)
        with atomic_path(view_dir / "maps.npz") as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)
    cam_centre_obj = t_obj_cam  # the camera centre (origin of the camera frame) in the object frame
    if camera_frame:
        pose = {"view": k, "frame": "camera", "turntable": False,
                "note": "points are in the camera frame (X_cam); no turntable pose is known",
                "R_obj_from_cam": np.eye(3).tolist(), "t_obj_from_cam": [0.0, 0.0, 0.0],
                "camera_center_obj": [0.0, 0.0, 0.0], "projector_center_obj": rig.projector_center_cam.tolist()}
    else:
        pose = {
            "view": k,
            "frame": "turntable",
            "turntable": True,
            "angle_rad": angle,
            "angle_deg": math.degrees(angle),
            "note": "points are X_obj = R_obj_from_cam @ X_cam + t_obj_from_cam",
            "R_obj_from_cam": R_obj_cam.tolist(),
            "t_obj_from_cam": t_obj_cam.tolist(),
            "R_cam_from_turntable": R_ct.tolist(),
            "t_cam_from_turntable": t_ct.tolist(),
            "T_turntable_from_object": T_tt_obj.tolist(),
            "camera_center_obj": cam_centre_obj.tolist(),
            "projector_center_obj": (R_obj_cam @ rig.projector_center_cam + t_obj_cam).tolist(),
        }
    atomic_write_json(view_dir / "pose.json", pose)
    timings["write"] = time.perf_counter() - t0
    progress(base + step, f"view {k + 1}/{views}: {len(cloud)} points")

    out = {
        "view": k,
        "angle_deg": None if camera_frame and views == 1 else math.degrees(angle),
        "points": len(cloud),
        "valid_fraction": maps.stats["valid_fraction"],
        "phase_noise_rad": None if not np.isfinite(maps.phase_noise) else maps.phase_noise,
        "noise_sigma": None if not np.isfinite(maps.noise_sigma) else maps.noise_sigma,
        "unwrap_failures": maps.stats["unwrap_failures"],
        "unwrap_failure_fraction": maps.stats["unwrap_failure_fraction"],
        "saturated_pixels": maps.stats["saturated_pixels"],
        "rejected": dict(cloud_cam.stats["rejected"]),
        "pixels": reason_counts(reasons),
        "quality_image": str(Path("views") / f"{k:02d}" / "quality.png"),
        "depth_mm": None if not len(cloud_cam) else
        [float(v) for v in np.percentile(cloud_cam.points[:, 2], [0, 50, 100])],
        "timings_s": timings,
    }
    if "depth" in cloud_cam.stats:
        out["depth_axis"] = cloud_cam.stats["depth"]
    if "subpixel_fraction" in maps.stats:
        out["subpixel_fraction"] = maps.stats["subpixel_fraction"]
    if truth_rms is not None:
        out["truth_rms_mm"] = truth_rms
    return out
