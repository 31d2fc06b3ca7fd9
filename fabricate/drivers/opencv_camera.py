"""A camera through OpenCV's ``VideoCapture``: a device index, a video file or an image sequence.

The source is what ``cv2.VideoCapture`` takes: ``0`` (or ``"0"``) for the first camera, a video
file, or an image-sequence pattern such as ``captures/frame_%03d.png`` (recorded captures replayed as
if they came from the camera, one file per ``capture()``). Frames are returned grey.

Live cameras buffer a few frames; ``flush_frames`` frames are grabbed and dropped before each
capture, so the frame returned was exposed after the projector settled.
"""
from __future__ import annotations

import logging

import numpy as np

from geometry.errors import DeviceError, InputError

log = logging.getLogger(__name__)


class OpenCVCamera:
    """``rig.devices.Camera`` over ``cv2.VideoCapture``.

    Parameters
    ----------
    source : int or str
        Device index, video file or image-sequence pattern.
    size : (int, int), optional
        Ask a live camera for this ``(width, height)``.
    flush_frames : int, optional
        Stale frames dropped before each capture; default 2 for live devices, 0 for files.
    exposure_units_per_ms : float
        Driver units of ``CAP_PROP_EXPOSURE`` per millisecond (V4L2 counts 100 us: 10).
    """

    def __init__(self, source, *, size=None, flush_frames: int | None = None, exposure_units_per_ms: float = 10.0):
        import cv2

        self._cv2 = cv2
        if isinstance(source, str) and source.strip().isdigit():
            source = int(source.strip())
        self.source = source
        self.live = isinstance(source, int)
        self._cap = cv2.VideoCapture(source)
        if not self._cap.isOpened():
            raise DeviceError(f"cannot open camera {source!r}",
                              hint="check [devices] camera: a device index, a video file or a pattern "
                                   "like frame_%03d.png")
        if size is not None and self.live:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(size[0]))
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(size[1]))
        self.flush_frames = (2 if self.live else 0) if flush_frames is None else int(flush_frames)
        self.exposure_units_per_ms = float(exposure_units_per_ms)
        w = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        self._pending = None
        if w <= 0 or h <= 0:  # some backends only know after the first frame
            self._pending = self._read()
            h, w = self._pending.shape[:2]
        self._size = (w, h)

    @property
    def size(self) -> tuple:
        return self._size

    def _read(self) -> np.ndarray:
        if self._cap is None:
            raise DeviceError(f"camera {self.source!r} is closed")
        ok, frame = self._cap.read()
        if not ok or frame is None:
            what = ("the camera delivered no frame" if self.live
                    else "no more frames (end of the video or image sequence)")
            raise DeviceError(f"camera {self.source!r}: {what}")
        if frame.ndim == 3:
            frame = self._cv2.cvtColor(frame, self._cv2.COLOR_BGR2GRAY)
        return frame

    def capture(self) -> np.ndarray:
        if self._pending is not None:
            frame, self._pending = self._pending, None
            return frame
        if self._cap is None:
            raise DeviceError(f"camera {self.source!r} is closed")
        for _ in range(self.flush_frames):
            self._cap.grab()
        frame = self._read()
        if frame.shape[:2] != (self._size[1], self._size[0]):
            raise DeviceError(f"camera {self.source!r} changed its frame size to {frame.shape[1]}x{frame.shape[0]}")
        return frame

    def set_exposure(self, exposure_ms: float) -> None:
        if not exposure_ms > 0:
            raise InputError(f"exposure must be positive, got {exposure_ms} ms")
        if self._cap is None:
            raise DeviceError(f"camera {self.source!r} is closed")
        if not self.live:
            return  # recorded frames have the exposure they were taken with
        if not self._cap.set(self._cv2.CAP_PROP_EXPOSURE, float(exposure_ms) * self.exposure_units_per_ms):
            log.warning("camera %r did not accept exposure %.3g ms", self.source, exposure_ms)

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
