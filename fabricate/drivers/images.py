"""The check every projector applies to the images it is given (the Projector contract of
:mod:`rig.devices`), shared by the drivers and the simulators."""
from __future__ import annotations

import numpy as np

from geometry.errors import InputError


def check_projector_image(image, size) -> np.ndarray:
    """Validate an image for a projector of ``size = (width, height)``; returns it as uint8."""
    image = np.asarray(image)
    w, h = size
    if image.shape[:2] != (h, w) or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise InputError(f"projector image has shape {image.shape}, the projector needs ({h}, {w}) or ({h}, {w}, 3)")
    if image.dtype != np.uint8:
        raise InputError(f"projector images must be uint8, got {image.dtype}")
    return image
