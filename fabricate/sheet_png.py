"""Preview of one sheet as PNG, drawn with OpenCV: cut red, score blue, engrave black."""
from __future__ import annotations

import cv2
import numpy as np

from geometry.errors import InputError
from geometry.files import atomic_path

BGR = {"cut": (0, 0, 220), "score": (220, 80, 0), "engrave": (30, 30, 30)}


def render_sheet(arts, sheet, *, px_per_mm: float = 2.0, margin: float | None = None) -> np.ndarray:
    """The sheet as an image ``(h, w, 3) uint8`` (BGR), y up on the sheet drawn up in the image."""
    W, H = float(sheet[0]), float(sheet[1])
    w, h = int(round(W * px_per_mm)), int(round(H * px_per_mm))
    img = np.full((h, w, 3), 255, np.uint8)
    shift = 3

    def px(P):
        P = np.asarray(P, float)
        q = np.column_stack([P[:, 0] * px_per_mm, (H - P[:, 1]) * px_per_mm])
        return np.round(q * (1 << shift)).astype(np.int32)

    fill = [px(a.outline) for a in arts]
    if fill:
        cv2.fillPoly(img, fill, (235, 245, 250), lineType=cv2.LINE_AA, shift=shift)
    if margin:
        m = margin * px_per_mm
        cv2.rectangle(img, (int(m), int(m)), (int(w - m), int(h - m)), (210, 210, 210), 1)
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), (150, 150, 150), 1)
    for a in arts:
        for g in a.engraves:
            cv2.polylines(img, [px(s) for s in g], False, BGR["engrave"], 1, cv2.LINE_AA, shift)
        if a.scores:
            cv2.polylines(img, [px(s) for s in a.scores], False, BGR["score"], 1, cv2.LINE_AA, shift)
    cv2.polylines(img, fill, True, BGR["cut"], 1, cv2.LINE_AA, shift)
    return img


def write_sheet_png(path, arts, sheet, *, px_per_mm: float = 2.0, margin: float | None = None):
    """Write one sheet's preview atomically; returns the path."""
    img = render_sheet(arts, sheet, px_per_mm=px_per_mm, margin=margin)
    with atomic_path(path, suffix=".png") as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise InputError("could not write the preview image", path=path)
    return path
