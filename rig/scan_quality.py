"""Why each camera pixel of a view did or did not become a point, as counts and as a picture.

``views/NN/quality.png`` shows the view's texture in grey where nothing was projected, and a colour
for every lit pixel: green where it made a point, and one colour per reason it did not (too weak,
saturated, a misread code, no triangulation, a decoded row that disagrees, a depth step or lonely
outlier, a flying pixel on the border of the decoded region, no normal). An operator sees at once
why a view is empty: all dark (no light: exposure, projector), all orange (saturated), all blue (the
calibration does not fit: no solution), all purple (rows disagree: the calibration's pose), or a
thin green rim (everything an outlier). Each filter's count goes to ``scan.json`` too.
"""
from __future__ import annotations

import numpy as np

from geometry.files import atomic_path

#: Pixel classes, in drawing order: (name, BGR colour, legend text).
CLASSES = (
    ("unlit", None, "no projector light"),
    ("point", (60, 200, 60), "point"),
    ("low_modulation", (90, 90, 90), "too little contrast"),
    ("saturated", (0, 140, 255), "saturated"),
    ("unwrap_failure", (200, 60, 200), "code misread"),
    ("out_of_range", (0, 200, 255), "outside the projector"),
    ("no_solution", (255, 120, 0), "no triangulation"),
    ("row_disagrees", (160, 40, 120), "row disagrees"),
    ("ray_gap", (160, 100, 40), "rays miss"),
    ("outliers", (40, 40, 230), "depth step or lonely outlier"),
    ("no_normal", (150, 150, 230), "no normal"),
    ("border_step", (200, 200, 40), "flying pixel on a border"),
)
CODES = {name: i for i, (name, _, _) in enumerate(CLASSES)}


def pixel_reasons(maps, cloud) -> np.ndarray:
    """Per camera pixel, the index into :data:`CLASSES` of what became of it.

    Parameters
    ----------
    maps : rig.phase_decode.PhaseMaps
    cloud : rig.triangulate.PointCloud
        Triangulated from ``maps`` (its ``stats["rejected_map"]`` gives the triangulation's reasons).

    Returns
    -------
    reasons : (h, w) uint8
    """
    from .triangulate import REJECTION_CODES

    h, w = maps.valid.shape
    out = np.zeros((h, w), np.uint8)
    for name in ("low_modulation", "out_of_range", "unwrap_failure", "saturated"):
        mask = maps.masks.get(name)
        if mask is not None:
            out[np.asarray(mask, bool) & ~maps.valid] = CODES[name]
    why = cloud.stats.get("rejected_map")
    if why is not None:
        for name, code in REJECTION_CODES.items():
            out[why == code] = CODES[name]
    if len(cloud):
        out[cloud.pixels[:, 0], cloud.pixels[:, 1]] = CODES["point"]
    return out


def reason_counts(reasons) -> dict:
    """Pixels per class, for ``scan.json``."""
    counts = np.bincount(np.asarray(reasons).ravel(), minlength=len(CLASSES))
    return {name: int(counts[i]) for i, (name, _, _) in enumerate(CLASSES)}


def write_quality_image(path, reasons, texture) -> None:
    """Write the quality picture (PNG, the camera's size, with a legend), atomically.

    Parameters
    ----------
    path : str or os.PathLike
    reasons : (h, w) uint8
        From :func:`pixel_reasons`.
    texture : (h, w) float
        The view's mean image, shown in grey under the unlit pixels.
    """
    import cv2

    h, w = reasons.shape
    tex = np.asarray(texture, np.float32)
    top = float(np.percentile(tex, 99.5)) if tex.size else 1.0
    grey = np.clip(tex / max(top, 1e-6) * 160, 0, 255).astype(np.uint8)
    image = np.repeat(grey[:, :, None], 3, axis=2)
    counts = np.bincount(reasons.ravel(), minlength=len(CLASSES))
    for i, (name, colour, _) in enumerate(CLASSES):
        if colour is not None and counts[i]:
            image[reasons == i] = colour
    scale = max(0.35, h / 1400)
    line = int(22 * scale / 0.5)
    y = line
    for i, (name, colour, text) in enumerate(CLASSES):
        if not counts[i] and name != "point":
            continue
        swatch = colour or (grey.mean(),) * 3
        cv2.rectangle(image, (8, y - line + 6), (8 + line - 6, y), tuple(int(c) for c in swatch), -1)
        cv2.putText(image, f"{text}: {counts[i]}", (12 + line, y - 3), cv2.FONT_HERSHEY_SIMPLEX, scale,
                    (255, 255, 255), max(1, int(2 * scale)), cv2.LINE_AA)
        y += line
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), image):
            raise OSError(f"could not write {path}")
