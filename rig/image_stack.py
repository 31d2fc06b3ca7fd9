"""Checking and stacking one capture's images, for the phase and the Gray-code decoders."""
from __future__ import annotations

import numpy as np

from geometry.errors import InputError


def as_image_stack(images, n_expected: int, what: str = "phase-shifting sequence", *,
                   order_hint: str = "the sequence order is: per axis, per level (coarse to fine), "
                                     "N phase steps",
                   grey_dtype=np.float32) -> np.ndarray:
    """Check and stack a capture: ``(n, h, w)``; colour (BGR) images become grey.

    Parameters
    ----------
    images : (n, h, w) or (n, h, w, 3) array, or a sequence of (h, w) or (h, w, 3) arrays
    n_expected : int
        Images the sequence must hold.
    what : str
        The sequence's name, for messages.
    order_hint : str
        What the operator is told when the count is wrong.
    grey_dtype : numpy dtype
        Type of the grey levels made from colour images (with OpenCV's BGR weights).

    Raises
    ------
    InputError
        When an image is missing, the sizes differ, or the count is not ``n_expected``.
    """
    if isinstance(images, np.ndarray) and images.ndim in (3, 4):
        stack = images
    else:
        images = list(images) if images is not None else []
        if not images:
            raise InputError(f"no images given for the {what}", hint=f"capture all {n_expected} images")
        missing = [i for i, im in enumerate(images) if im is None]
        if missing:
            raise InputError(f"image(s) {missing} of the {what} are missing (could not be read)",
                             hint="check the capture folder; every image must be present")
        shapes = [np.shape(im) for im in images]
        if len(set(shapes)) != 1:
            first = shapes[0]
            odd = [i for i, s in enumerate(shapes) if s != first]
            raise InputError(f"images of the {what} differ in size: image 0 is {first}, image(s) {odd} "
                             f"are {sorted(set(shapes[i] for i in odd))}",
                             hint="every image of one capture must come from the same camera mode")
        dtypes = {np.asarray(im).dtype for im in images}
        if len(dtypes) != 1:
            raise InputError(f"images of the {what} have different pixel types: {sorted(map(str, dtypes))}")
        stack = np.stack([np.asarray(im) for im in images])
    if stack.ndim == 4 and stack.shape[-1] in (3, 4):
        # BGR as OpenCV reads it; the weights of cv2.cvtColor(..., COLOR_BGR2GRAY)
        stack = (stack[..., 0] * 0.114 + stack[..., 1] * 0.587 + stack[..., 2] * 0.299).astype(grey_dtype)
    if stack.ndim != 3:
        raise InputError(f"expected grey images (n, h, w) for the {what}, got an array of shape {stack.shape}")
    if stack.shape[0] != n_expected:
        raise InputError(f"the {what} needs {n_expected} images, got {stack.shape[0]}", hint=order_hint)
    return stack
