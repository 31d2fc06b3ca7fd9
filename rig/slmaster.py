"""SLMaster's "SinusCompleGrayCode" sequence and its calibration file, so that its recordings scan here.

SLMaster (Practice3DVision/SLMaster, ``src/algorithm/cpuStructuredLight/sinus_comple_graycode_pattern.cpp``)
projects, for vertical fringes on a ``width``-pixel-wide pattern with ``cycles`` periods of
``P = width // cycles`` pixels:

=====================  ===========================================================================
images ``0 .. N-1``    ``127.5 + 127.5 cos(phi(k) + 2 pi i / N)`` at projector column ``k``, with
                       ``phi(k) = 2 pi (k mod P) / P - pi``
images ``N .. N+L``    ``L + 1 = log2(cycles) + 1`` complementary Gray-code images: image ``j``
                       splits the width into ``2^(j+1)`` blocks that follow the reflected binary
                       code (the first ``L`` give the period, the last one half-periods)
=====================  ===========================================================================

and decodes (as ``computePhaseMap``, ``computeFloorMap``, ``unwrapPhaseMap``): wrapped phase
``-atan2(sum I_i sin(2 pi i / N), sum I_i cos(2 pi i / N))``, each Gray-code bit ``image > mean of
the fringe images``, the period ``K1`` from the first ``L`` bits, ``K2 = (2 K1 + bit_L + 1) // 2``
from all of them, and the fringe order ``K2`` where ``phi <= -pi/2``, ``K2 - 1`` where ``phi >= pi/2``
and ``K1`` in between, so that a blurred period edge is read from the code whose edge lies half a
period away. The unwrapped phase ``phi + 2 pi order + pi`` is ``2 pi k / P``: the projector column is
``P / (2 pi)`` times it, with pixel centres at whole numbers (our convention).

Its calibration (``caliInfo.yml``, OpenCV FileStorage) holds ``M1``/``D1`` (camera), ``S`` (camera
size), ``M4``/``D4`` (projector) and ``Rlp``/``Tlp``. ``Rlp``/``Tlp`` map camera coordinates to
projector coordinates (``X_proj = Rlp X_cam + Tlp``, OpenCV's ``stereoCalibrate`` convention): read
the other way round, the plaque of ``shared/data/captures/slmaster_plaque`` lies 2.7 to 5.7 m away
and 150 mm from flat; this way it lies at 0.69 to 0.78 m and its border is flat to a fraction of a
millimetre (``tests/rig/test_slmaster.py``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from geometry.errors import InputError

from .image_stack import as_image_stack
from .phase_decode import PhaseMaps, fit_noise, full_scale_of

TWO_PI = 2 * np.pi
#: What an operator is told when an SLMaster recording holds the wrong number of images.
ORDER_HINT = "the N phase-shifted fringes first, then the log2(cycles) + 1 complementary Gray-code images"


@dataclass(frozen=True)
class SinusCompleGrayCode:
    """The layout of one SinusCompleGrayCode capture.

    Parameters
    ----------
    width : int
        Pattern width in projector pixels (the axis the fringes encode).
    height : int
        Pattern height.
    shifts : int
        Phase steps ``N`` (SLMaster's ``shiftTime``; its monocular rig uses 12).
    cycles : int
        Fringe periods over the width, a power of two (SLMaster's ``cycles``; 32).
    """

    width: int = 1920
    height: int = 1024
    shifts: int = 12
    cycles: int = 32

    def __post_init__(self):
        if int(self.shifts) < 3:
            raise InputError(f"SinusCompleGrayCode needs at least 3 phase shifts, got {self.shifts}")
        c = int(self.cycles)
        if c < 2 or c & (c - 1):
            raise InputError(f"SinusCompleGrayCode cycles must be a power of two, got {self.cycles}")
        if self.width // c < 4:
            raise InputError(f"{self.cycles} cycles over {self.width} pixels leave under 4 pixels a period")

    @property
    def period(self) -> int:
        """Pixels per fringe period (SLMaster's integer ``width / cycles``)."""
        return int(self.width) // int(self.cycles)

    @property
    def gray_bits(self) -> int:
        """Complementary Gray-code images: ``log2(cycles) + 1``."""
        return int(round(math.log2(int(self.cycles)))) + 1

    @property
    def n_images(self) -> int:
        return int(self.shifts) + self.gray_bits

    def describe(self) -> str:
        return (f"SLMaster SinusCompleGrayCode: {self.shifts} phase shifts, {self.cycles} cycles of "
                f"{self.period} px, {self.gray_bits} Gray-code images ({self.n_images} images)")


def slmaster_patterns(layout: SinusCompleGrayCode) -> np.ndarray:
    """The projector images of the sequence, as SLMaster's ``generate`` makes them.

    Returns
    -------
    patterns : (n_images, height, width) uint8
    """
    w, h, P = int(layout.width), int(layout.height), layout.period
    k = np.arange(w)
    phi = (k % P) / P * TWO_PI - np.pi
    out = np.empty((layout.n_images, h, w), np.uint8)
    for i in range(layout.shifts):
        line = (127.5 + 127.5 * np.cos(phi + TWO_PI * i / layout.shifts)).astype(np.uint8)
        out[i] = line[None, :]
    for j in range(layout.gray_bits):
        blocks = 2 ** (j + 1)
        block = np.minimum(k // (w // blocks), blocks - 1)  # the last partial block keeps the last value
        gray = block ^ (block >> 1)
        out[layout.shifts + j] = np.where(gray & 1, 255, 0).astype(np.uint8)[None, :]
    return out


def decode_slmaster(images, layout: SinusCompleGrayCode, *, full_scale: float | None = None,
                    shadow_modulation: float | None = None, min_modulation: float | None = None) -> PhaseMaps:
    """Decode a SinusCompleGrayCode capture into projector columns per camera pixel.

    Parameters
    ----------
    images : (n, h, w) array or sequence of (h, w) arrays
        The capture in SLMaster's order (fringes, then Gray code); ``n = layout.n_images``.
    layout : SinusCompleGrayCode
    full_scale : float, optional
        Saturation level (default: the integer type's maximum).
    shadow_modulation, min_modulation : float, optional
        Modulation below which a pixel is in shadow, or too weak to trust; default 1% and 2.5% of
        the full scale, as for our own phase sequence.

    Returns
    -------
    PhaseMaps
        ``column`` in projector pixels, no rows; ``masks["unwrap_failure"]`` where the half-period
        Gray-code bit contradicts the phase (a misread code).
    """
    stack = as_image_stack(images, layout.n_images, "SLMaster SinusCompleGrayCode sequence", order_hint=ORDER_HINT)
    n_img, h, w = stack.shape
    if full_scale is None:
        full_scale = full_scale_of(stack.dtype)
    ref = full_scale if full_scale is not None else 255.0
    shadow_modulation = 0.01 * ref if shadow_modulation is None else float(shadow_modulation)
    min_modulation = 0.025 * ref if min_modulation is None else float(min_modulation)
    N = int(layout.shifts)
    f32 = np.float32
    delta = TWO_PI * np.arange(N) / N
    S = np.zeros((h, w), f32)
    C = np.zeros((h, w), f32)
    A = np.zeros((h, w), f32)
    Q = np.zeros((h, w), f32)
    vmax = stack[0].copy()
    for i in range(N):
        x = stack[i].astype(f32)
        S += f32(np.sin(delta[i])) * x
        C += f32(np.cos(delta[i])) * x
        A += x
        Q += x * x
        np.maximum(vmax, stack[i], out=vmax)
    A /= f32(N)
    phi = -np.arctan2(S, C)  # SLMaster's sign: the fringe's phase, in (-pi, pi]
    B = np.hypot(S, C) * f32(2.0 / N)
    # residual of the least-squares sinusoid, N - 3 degrees of freedom per pixel
    var = np.maximum(Q - f32(N) * A * A - f32(N / 2) * B * B, 0) / f32(N - 3) if N > 3 else np.zeros_like(A)

    binary = np.zeros((h, w), np.int32)
    bit = np.zeros((h, w), bool)
    L = layout.gray_bits - 1
    for j in range(L):
        np.logical_xor(bit, stack[N + j] > A, out=bit)
        binary = (binary << 1) | bit
    K1 = binary
    np.logical_xor(bit, stack[N + L] > A, out=bit)
    half_code = (K1 << 1) | bit
    K2 = (half_code + 1) // 2
    order = np.where(phi <= -np.pi / 2, K2, np.where(phi >= np.pi / 2, K2 - 1, K1))
    column = (phi + f32(np.pi) + f32(TWO_PI) * order) * f32(layout.period / TWO_PI)
    # The half-period bit must agree with the phase: it is 1 on the period's second half, where
    # phi >= 0. Within a quarter period of the half's edges (phi near 0 or +-pi) a blurred edge may
    # read either way; in between, a disagreement is a misread code.
    unwrap_fail = (bit != (phi >= 0)) & (np.abs(np.abs(phi) - f32(np.pi / 2)) < f32(np.pi / 4))

    shadow = B < shadow_modulation
    low = ~shadow & (B < min_modulation)
    saturated = ~shadow & (vmax >= full_scale) if full_scale is not None else np.zeros((h, w), bool)
    out_of_range = ~shadow & ((K1 >= layout.cycles) | (order < 0) | (column > layout.width - 0.5))
    valid = ~(shadow | low | saturated | out_of_range)
    unwrap_fail &= valid
    valid &= ~unwrap_fail

    (a0, b0), noise_sigma, phase_noise, snr = fit_noise(A.ravel(), var.ravel(), B.ravel(), valid.ravel(), N)
    snr = snr.reshape(h, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        std = f32(np.sqrt(2.0 / N) * layout.period / TWO_PI) / snr
    n_valid = int(valid.sum())
    n_fail = int(unwrap_fail.sum())
    stats = {"pixels": h * w, "valid_pixels": n_valid, "valid_fraction": n_valid / (h * w),
             "unwrap_failures": n_fail, "unwrap_failure_fraction": n_fail / max(n_valid + n_fail, 1),
             "saturated_pixels": int(saturated.sum()), "shadow_pixels": int(shadow.sum()),
             "low_modulation_pixels": int(low.sum()), "noise_sigma": noise_sigma, "phase_noise_rad": phase_noise,
             "sequence": layout.describe(), "axes": ["columns"], "column_quantum": 0.0}
    return PhaseMaps(column=np.where(valid, column, np.nan).astype(np.float64), row=None, valid=valid, mean=A,
                     modulation=B, quality=np.where(valid, snr, 0).astype(f32),
                     coord_std=np.where(valid, std, np.inf).astype(f32),
                     masks={"shadow": shadow, "low_modulation": low, "saturated": saturated,
                            "unwrap_failure": unwrap_fail, "out_of_range": out_of_range},
                     wrapped={}, level_modulation={}, noise_sigma=noise_sigma, phase_noise=phase_noise,
                     noise_model=(a0, b0), stats=stats)


def read_slmaster_calibration(path, projector_size) -> dict:
    """Convert SLMaster's ``caliInfo.yml`` into a Leafweave CALIB document (no turntable axis).

    Parameters
    ----------
    path : str or os.PathLike
        The FileStorage file with ``M1``, ``D1``, ``S``, ``M4``, ``D4``, ``Rlp``, ``Tlp``.
    projector_size : (int, int)
        ``(width, height)`` of the projector's patterns (SLMaster's files do not hold it; its
        monocular DLP4710 rig uses 1920 x 1024).

    Returns
    -------
    dict
        A document for :func:`rig.calibration.save_calibration`.
    """
    import cv2

    from .calibration import calibration_document
    from .camera_model import PinholeModel

    path = Path(path)
    if not path.is_file():
        raise InputError("calibration file not found", path=path)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error:
        fs = None
    if fs is None or not fs.isOpened():
        raise InputError("not an OpenCV FileStorage file (YAML/XML)", path=path,
                         hint="give SLMaster's caliInfo.yml as it was written")
    try:
        mats = {}
        for key in ("M1", "D1", "S", "M4", "D4", "Rlp", "Tlp"):
            node = fs.getNode(key)
            mats[key] = None if node.empty() else node.mat()
    finally:
        fs.release()
    missing = [k for k, v in mats.items() if v is None]
    if missing:
        raise InputError(f"not an SLMaster calibration: it lacks {', '.join(missing)}", path=path,
                         hint="an SLMaster monocular calibration holds M1, D1, S, M4, D4, Rlp and Tlp")
    try:
        camera = PinholeModel(K=mats["M1"], dist=mats["D1"].ravel(), size=tuple(int(v) for v in mats["S"].ravel()[:2]))
        projector = PinholeModel(K=mats["M4"], dist=mats["D4"].ravel(), size=tuple(int(v) for v in projector_size))
        R, t = np.asarray(mats["Rlp"], float), np.asarray(mats["Tlp"], float).reshape(3)
        return calibration_document(camera=camera, projector=projector, R_proj_from_cam=R, t_proj_from_cam=t,
                                    rms={"camera": None, "projector": None, "stereo": None},
                                    extra={"imported_from": {"format": "SLMaster caliInfo.yml", "path": str(path),
                                                             "pose": "X_proj = Rlp X_cam + Tlp"}})
    except (ValueError, TypeError) as exc:
        raise InputError(f"the SLMaster calibration is malformed: {exc}", path=path) from None
    except InputError as exc:
        raise InputError(exc.message, path=path, hint=exc.hint) from None
