"""The CALIB file: one JSON document with everything the scanner needs to know about the rig.

Its top level holds exactly the keys of :meth:`rig.camera_model.RigGeometry.to_json` (camera and
projector models, the projector pose, the turntable axis), so ``RigGeometry.from_json`` reads it
directly; around them it keeps the image sizes, the RMS figures, the board, and what each pose
contributed. ``turntable_axis_point_cam`` / ``turntable_axis_dir_cam`` are null when no turntable
views were given; :func:`load_calibration` then refuses to hand the rig to a scanner that needs them.

Written atomically (temporary name, then rename); exportable to OpenCV's FileStorage format
(``.yml``, ``.yaml``, ``.xml``, ``.json``) for other tools.
"""
from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

import cv2
import numpy as np

from geometry.errors import InputError
from geometry.files import atomic_path, atomic_write_json

from .camera_model import PIXEL_CONVENTION, PinholeModel, RigGeometry

FORMAT = "leafweave-calibration"
VERSION = 1


def calibration_document(*, camera: PinholeModel, projector: PinholeModel, R_proj_from_cam, t_proj_from_cam,
                         turntable_axis_point_cam=None, turntable_axis_dir_cam=None, rms: dict,
                         extra: dict | None = None) -> dict:
    """Assemble a CALIB document (a JSON-able dict).

    Parameters
    ----------
    camera, projector : PinholeModel
    R_proj_from_cam : (3, 3) float
    t_proj_from_cam : (3,) float
        ``X_proj = R @ X_cam + t``, millimetres.
    turntable_axis_point_cam, turntable_axis_dir_cam : (3,) float or None
        The turntable axis in the camera frame, or None when not calibrated.
    rms : dict
        Reprojection RMS figures in pixels (``camera``, ``projector``, ``stereo``, ...).
    extra : dict, optional
        More JSON-able keys (board, poses, timings, ...).
    """
    R = np.asarray(R_proj_from_cam, float)
    t = np.asarray(t_proj_from_cam, float).reshape(3)
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "units": "mm",
        "pixel_convention": PIXEL_CONVENTION,
        "frames": "X_proj = R_proj_from_cam @ X_cam + t_proj_from_cam; the turntable axis is in the camera frame",
        "camera": camera.to_json(),
        "projector": projector.to_json(),
        "camera_size": list(camera.size),
        "projector_size": list(projector.size),
        "R_proj_from_cam": R.tolist(),
        "t_proj_from_cam": t.tolist(),
        "turntable_axis_point_cam": None if turntable_axis_point_cam is None
        else np.asarray(turntable_axis_point_cam, float).reshape(3).tolist(),
        "turntable_axis_dir_cam": None if turntable_axis_dir_cam is None
        else (np.asarray(turntable_axis_dir_cam, float).reshape(3) /
              np.linalg.norm(turntable_axis_dir_cam)).tolist(),
        "rms": {k: (None if v is None else float(v)) for k, v in rms.items()},
    }
    if extra:
        for key, value in extra.items():
            if key in doc:
                raise ValueError(f"extra key {key!r} would overwrite a calibration field")
            doc[key] = value
    return doc


def save_calibration(path, doc: dict) -> Path:
    """Write a CALIB document atomically; ``.yml``/``.yaml``/``.xml`` also get an OpenCV export.

    The JSON document is always what is written to ``path`` when it ends in ``.json`` (or has no
    OpenCV suffix). Returns the path written.
    """
    path = Path(path)
    _check_document(doc, path)
    if path.suffix.lower() in (".yml", ".yaml", ".xml"):
        return export_filestorage(doc, path)
    atomic_write_json(path, doc)
    return path


def _check_document(doc: dict, path) -> None:
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError("not a Leafweave calibration file", path=path,
                         hint="run `rig calibrate` to make one")
    if int(doc.get("version", 0)) > VERSION:
        raise InputError(f"calibration file version {doc.get('version')} is newer than this program ({VERSION})",
                         path=path, hint="update Leafweave")
    for key in ("camera", "projector", "R_proj_from_cam", "t_proj_from_cam"):
        if doc.get(key) is None:
            raise InputError(f"calibration file lacks {key!r}", path=path, hint="re-run `rig calibrate`")


def read_calibration(path) -> dict:
    """Read and check a CALIB document (JSON) and return it as a dict."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("calibration file not found", path=path,
                         hint="run `rig calibrate --out` first, or give the right path") from None
    except OSError as exc:
        raise InputError(f"cannot read the calibration file: {exc.strerror}", path=path) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        if path.suffix.lower() in (".yml", ".yaml", ".xml"):
            raise InputError("this is another tool's calibration (OpenCV FileStorage), not a Leafweave one", path=path,
                             hint="convert it first: rig calibrate --import FILE --projector-size WxH --out "
                                  "calibration.json") from None
        raise InputError(f"calibration file is not valid JSON (line {exc.lineno}: {exc.msg})", path=path,
                         hint="re-run `rig calibrate`; the file may have been edited by hand") from None
    _check_document(doc, path)
    return doc


def load_calibration(path, *, require_turntable: bool = False) -> RigGeometry:
    """The rig the scanner uses, from a CALIB file.

    Parameters
    ----------
    path : str or os.PathLike
        A CALIB JSON file written by :func:`save_calibration` (or ``rig calibrate``).
    require_turntable : bool
        Refuse a calibration without a turntable axis (for scans of several turntable views). When
        False, such a file gives a rig without a turntable (``RigGeometry.has_turntable`` False),
        whose scans stay in the camera frame.

    Returns
    -------
    RigGeometry
    """
    doc = read_calibration(path)
    has_axis = doc.get("turntable_axis_point_cam") is not None and doc.get("turntable_axis_dir_cam") is not None
    if not has_axis and require_turntable:
        raise InputError("calibration has no turntable axis", path=path,
                         hint="calibrate with board views at several turntable angles (--turntable-captures), "
                              "or scan one view (--views 1)")
    try:
        return RigGeometry.from_json(doc)
    except InputError as exc:
        raise InputError(exc.message, path=path, hint=exc.hint) from None


def export_filestorage(doc: dict, path) -> Path:
    """Write the calibration in OpenCV's FileStorage format (``.yml``, ``.yaml``, ``.xml`` or ``.json``).

    Keys: ``camera_matrix``, ``camera_distortion``, ``camera_size``, ``projector_matrix``,
    ``projector_distortion``, ``projector_size``, ``R`` and ``T`` (``X_proj = R X_cam + T``, mm),
    ``turntable_axis_point``, ``turntable_axis_dir`` (when calibrated), ``camera_rms``,
    ``projector_rms``, ``stereo_rms``. Read back with ``cv2.FileStorage(path, cv2.FILE_STORAGE_READ)``.
    """
    path = Path(path)
    _check_document(doc, path)
    suffix = path.suffix.lower()
    if suffix not in (".yml", ".yaml", ".xml", ".json"):
        raise InputError(f"OpenCV FileStorage needs a .yml, .yaml, .xml or .json name, got {path.name!r}")
    with atomic_path(path) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        try:
            fs.write("camera_matrix", np.asarray(doc["camera"]["K"], float))
            fs.write("camera_distortion", np.asarray(doc["camera"]["dist"], float).reshape(1, -1))
            fs.write("camera_size", np.asarray(doc["camera"]["size"], np.int32).reshape(1, 2))
            fs.write("projector_matrix", np.asarray(doc["projector"]["K"], float))
            fs.write("projector_distortion", np.asarray(doc["projector"]["dist"], float).reshape(1, -1))
            fs.write("projector_size", np.asarray(doc["projector"]["size"], np.int32).reshape(1, 2))
            fs.write("R", np.asarray(doc["R_proj_from_cam"], float))
            fs.write("T", np.asarray(doc["t_proj_from_cam"], float).reshape(3, 1))
            if doc.get("turntable_axis_point_cam") is not None:
                fs.write("turntable_axis_point", np.asarray(doc["turntable_axis_point_cam"], float).reshape(3, 1))
                fs.write("turntable_axis_dir", np.asarray(doc["turntable_axis_dir_cam"], float).reshape(3, 1))
            for key in ("camera", "projector", "stereo", "turntable"):
                value = (doc.get("rms") or {}).get(key)
                if value is not None:
                    fs.write(f"{key}_rms", float(value))
            fs.write("units", "mm")
        finally:
            fs.release()
    return path


def read_filestorage(path) -> dict:
    """Read back what :func:`export_filestorage` wrote (arrays as numpy, sizes as tuples)."""
    path = Path(path)
    if not path.exists():
        raise InputError("OpenCV calibration file not found", path=path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        out = {}
        for key in ("camera_matrix", "camera_distortion", "projector_matrix", "projector_distortion", "R", "T",
                    "turntable_axis_point", "turntable_axis_dir"):
            node = fs.getNode(key)
            if not node.empty():
                out[key] = node.mat()
        for key in ("camera_size", "projector_size"):
            node = fs.getNode(key)
            if not node.empty():
                out[key] = tuple(int(v) for v in node.mat().ravel())
        for key in ("camera_rms", "projector_rms", "stereo_rms", "turntable_rms"):
            node = fs.getNode(key)
            if not node.empty():
                out[key] = node.real()
    finally:
        fs.release()
    return out
