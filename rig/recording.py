"""Recorded captures: the image files of a scan made earlier, by this station or by another tool.

A recording is named the way OpenCV names image sequences, ``DIR/frame_%04d.png`` (numbered from 0
or 1, without gaps), or by a folder (its images in name order) or a glob (``DIR/*.bmp``). All its
images are read up front, so that a recording of the wrong length or size is refused before
anything is decoded, with the file and the expected count in the message.
"""
from __future__ import annotations

import glob
import re
from pathlib import Path

import numpy as np

from geometry.errors import InputError

IMAGE_SUFFIXES = (".png", ".bmp", ".tif", ".tiff", ".jpg", ".jpeg", ".pgm", ".ppm")
_PRINTF = re.compile(r"%0?(\d*)d")


def recording_files(spec) -> list[Path]:
    """The image files of a recording, in order.

    Parameters
    ----------
    spec : str or os.PathLike
        A printf-style sequence (``DIR/frame_%04d.png``), a folder, or a glob pattern.

    Returns
    -------
    list of Path
    """
    text = str(spec)
    if _PRINTF.search(text):
        files = []
        for first in (0, 1):
            index = first
            while Path(_PRINTF.sub(lambda m: f"{index:0{m.group(1) or 1}d}", text, count=1)).is_file():
                files.append(Path(_PRINTF.sub(lambda m: f"{index:0{m.group(1) or 1}d}", text, count=1)))
                index += 1
            if files:
                break
        where = Path(text).parent
    elif Path(text).is_dir():
        where = Path(text)
        files = sorted(p for p in where.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    else:
        where = Path(text).parent
        files = sorted(Path(p) for p in glob.glob(text) if Path(p).suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError("no images found for the recording", path=text,
                         hint="name the images like 'DIR/frame_%04d.png' (numbered from 0 or 1), a folder of "
                              "images, or a glob such as 'DIR/*.png'" + ("" if where.is_dir() else
                                                                          f"; the folder {where} does not exist"))
    return files


def read_recording(files) -> np.ndarray:
    """Read a recording's images as one grey stack ``(n, h, w)`` (colour images become grey).

    Raises
    ------
    InputError
        An unreadable file, or images of different sizes or pixel types (named).
    """
    import cv2

    frames = []
    for path in files:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise InputError("cannot read this image", path=path, hint="check that the file is a whole image")
        if image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
        if frames and (image.shape != frames[0].shape or image.dtype != frames[0].dtype):
            raise InputError(f"this image is {image.shape[1]}x{image.shape[0]} {image.dtype}, the recording's first "
                             f"({files[0].name}) is {frames[0].shape[1]}x{frames[0].shape[0]} {frames[0].dtype}",
                             path=path, hint="every image of a recording must come from the same camera mode")
        frames.append(image)
    return np.stack(frames)
