"""Complementary Gray-code patterns in OpenCV's ``GrayCodePattern`` layout, and a vectorised decoder.

The sequence is the one ``cv2.structured_light.GrayCodePattern`` generates, followed by the white and
black frames that ``getImagesForShadowMasks`` gives, which is also how real datasets recorded with
OpenCV's tools are laid out:

=========================  =====================================================================
index                      image
=========================  =====================================================================
``2 i``, ``2 i + 1``       column bit ``i`` (most significant first) and its inverse,
                           ``i = 0 .. n_col_bits - 1``
``2 n_col_bits + 2 j``,    row bit ``j`` (most significant first) and its inverse
``... + 1``
``n_patterns``             white (everything lit)
``n_patterns + 1``         black (nothing lit)
=========================  =====================================================================

with ``n_col_bits = ceil(log2(width))``, ``n_row_bits = ceil(log2(height))`` and
``n_patterns = 2 (n_col_bits + n_row_bits)``. A 1024 x 768 projector has 40 patterns, 42 images.

Decoding follows ``GrayCodePattern::getProjPixel`` exactly (a bit is 1 where the pattern is brighter
than its inverse; a pixel fails where any pair differs by less than ``white_threshold`` or the code
falls outside the projector), plus OpenCV's shadow mask (white minus black above ``black_threshold``),
but for all pixels at once in numpy instead of one ``getProjPixel`` call per pixel.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from geometry.errors import InputError

from .image_stack import as_image_stack

#: OpenCV's defaults (the "3D Underworld" values): minimum pattern/inverse difference, and minimum
#: white/black difference, in 8-bit grey levels.
DEFAULT_WHITE_THRESHOLD = 5
DEFAULT_BLACK_THRESHOLD = 40


def _bits(n: int) -> int:
    # The same floating-point expression as OpenCV's computeNumberOfPatternImages, so that the bit
    # counts agree for every size, including exact powers of two.
    return int(math.ceil(math.log(float(n)) / math.log(2.0)))


@dataclass(frozen=True)
class GrayCodeLayout:
    """The image layout of a Gray-code sequence for one projector size.

    Parameters
    ----------
    width, height : int
        Projector size in pixels.
    """

    width: int
    height: int

    def __post_init__(self):
        if int(self.width) < 2 or int(self.height) < 2:
            raise InputError(f"projector size {self.width}x{self.height} is too small for Gray codes",
                             hint="give the projector's resolution, e.g. --projector-size 1024x768")

    @property
    def n_col_bits(self) -> int:
        return _bits(self.width)

    @property
    def n_row_bits(self) -> int:
        return _bits(self.height)

    @property
    def n_patterns(self) -> int:
        """Pattern images without white and black (what ``getNumberOfPatternImages`` returns)."""
        return 2 * (self.n_col_bits + self.n_row_bits)

    @property
    def n_images(self) -> int:
        """Images of a whole capture: the patterns, then white, then black."""
        return self.n_patterns + 2

    @property
    def white_index(self) -> int:
        return self.n_patterns

    @property
    def black_index(self) -> int:
        return self.n_patterns + 1


def gray_code(values):
    """Reflected binary Gray code of non-negative integers: ``g = v ^ (v >> 1)``."""
    values = np.asarray(values, dtype=np.int64)
    return values ^ (values >> 1)


def graycode_patterns(projector_size, *, white_black: bool = True, low: int = 0, high: int = 255):
    """Generate the Gray-code sequence exactly as OpenCV's ``GrayCodePattern.generate`` does.

    Parameters
    ----------
    projector_size : (int, int)
        ``(width, height)`` of the projector.
    white_black : bool
        Append the white and black frames (``getImagesForShadowMasks``), as a capture holds them.
    low, high : int
        Grey levels of dark and lit stripes (OpenCV uses 0 and 255).

    Returns
    -------
    patterns : (n, height, width) uint8
        ``n = layout.n_images`` with white/black, else ``layout.n_patterns``.
    """
    width, height = (int(v) for v in projector_size)
    layout = GrayCodeLayout(width, height)
    n = layout.n_images if white_black else layout.n_patterns
    out = np.empty((n, height, width), dtype=np.uint8)
    col_code = gray_code(np.arange(width))
    row_code = gray_code(np.arange(height))
    low, high = np.uint8(low), np.uint8(high)
    for i in range(layout.n_col_bits):
        bit = (col_code >> (layout.n_col_bits - 1 - i)) & 1
        stripe = np.where(bit == 1, high, low)
        out[2 * i] = stripe[None, :]
        out[2 * i + 1] = np.where(bit == 1, low, high)[None, :]
    base = 2 * layout.n_col_bits
    for j in range(layout.n_row_bits):
        bit = (row_code >> (layout.n_row_bits - 1 - j)) & 1
        out[base + 2 * j] = np.where(bit == 1, high, low)[:, None]
        out[base + 2 * j + 1] = np.where(bit == 1, low, high)[:, None]
    if white_black:
        out[layout.white_index] = high
        out[layout.black_index] = low
    return out


@dataclass(frozen=True)
class GrayCodeMaps:
    """Per-camera-pixel result of Gray-code decoding.

    Attributes
    ----------
    column, row : (h, w) int32
        Projector column and row of each camera pixel (meaningful where ``valid``).
    valid : (h, w) bool
        ``code_ok & lit``: decoded and not in shadow.
    code_ok : (h, w) bool
        Where ``getProjPixel`` would succeed (every pattern/inverse pair differs by at least the
        white threshold, and the code lies inside the projector).
    lit : (h, w) bool
        OpenCV's shadow mask: white minus black above the black threshold.
    contrast : (h, w) float32
        The smallest pattern/inverse difference over all bits, in image units: a per-pixel quality.
    """

    column: np.ndarray
    row: np.ndarray
    valid: np.ndarray
    code_ok: np.ndarray
    lit: np.ndarray
    contrast: np.ndarray


#: What an operator is told when a Gray-code capture holds the wrong number of images.
ORDER_HINT = "pattern and inverse per bit, columns then rows, then white, then black"
#: The same for a columns-only recording.
COLUMNS_ORDER_HINT = "pattern and inverse per column bit, then white, then black"


def decode_graycode(images, projector_size, *, white_threshold: float = DEFAULT_WHITE_THRESHOLD,
                    black_threshold: float = DEFAULT_BLACK_THRESHOLD,
                    white_black: bool = True, rows: bool = True) -> GrayCodeMaps:
    """Decode a captured Gray-code sequence to projector (column, row) per camera pixel.

    Parameters
    ----------
    images : (n, h, w) array or sequence of (h, w) arrays
        The capture in sequence order (see the module docstring). Any integer or float grey levels;
        colour images (h, w, 3) in BGR are converted to grey. Thresholds are in the same units.
    projector_size : (int, int)
        ``(width, height)`` of the projector the sequence was made for.
    white_threshold : float
        Smallest accepted difference between a pattern and its inverse (OpenCV: 5).
    black_threshold : float
        Smallest accepted difference between white and black (OpenCV: 40). Only used when the
        sequence holds white and black frames.
    white_black : bool
        Whether ``images`` ends with white and black frames.
    rows : bool
        Whether the sequence holds the row bits (OpenCV's layout does; a columns-only recording
        has the column pairs, then white and black). Without, ``row`` is 0.

    Returns
    -------
    GrayCodeMaps
    """
    width, height = (int(v) for v in projector_size)
    layout = GrayCodeLayout(width, height)
    n_patterns = layout.n_patterns if rows else 2 * layout.n_col_bits
    n_expected = n_patterns + 2 if white_black else n_patterns
    stack = as_image_stack(images, n_expected, "Gray-code sequence" + ("" if rows else " (columns only)"),
                           order_hint=ORDER_HINT if rows else COLUMNS_ORDER_HINT, grey_dtype=np.float64)
    # Signed differences in a type that cannot overflow: int16 for 8-bit, int32 for 16-bit.
    if stack.dtype == np.uint8:
        work = np.int16
    elif np.issubdtype(stack.dtype, np.integer):
        work = np.int32
    else:
        work = np.float32
    shape = stack.shape[1:]
    code_ok = np.ones(shape, dtype=bool)
    contrast = np.full(shape, np.inf, dtype=np.float32)

    def decode_axis(first: int, n_bits: int):
        value = np.zeros(shape, dtype=np.int32)
        binary = np.zeros(shape, dtype=bool)
        for i in range(n_bits):
            diff = stack[first + 2 * i].astype(work) - stack[first + 2 * i + 1].astype(work)
            mag = np.abs(diff)
            np.minimum(contrast, mag, out=contrast, casting="unsafe")
            code_ok[mag < white_threshold] = False
            # Gray to binary: b_i = b_(i-1) xor g_i, most significant bit first.
            np.logical_xor(binary, diff > 0, out=binary)
            value |= binary.astype(np.int32) << (n_bits - 1 - i)
        return value

    column = decode_axis(0, layout.n_col_bits)
    row = decode_axis(2 * layout.n_col_bits, layout.n_row_bits) if rows else np.zeros(shape, np.int32)
    code_ok &= (column < width) & (row < height)
    if white_black:
        white = stack[n_patterns].astype(work)
        black = stack[n_patterns + 1].astype(work)
        lit = np.abs(white - black) > black_threshold
    else:
        lit = np.ones(shape, dtype=bool)
    return GrayCodeMaps(column=column, row=row, valid=code_ok & lit, code_ok=code_ok, lit=lit,
                        contrast=contrast)


def subpixel_columns(images, maps: GrayCodeMaps, projector_size):
    """Sub-pixel projector columns from the crossings of each column bit's pattern and inverse.

    Between two neighbouring camera pixels of one row whose whole-pixel columns are ``c`` and
    ``c + 1``, exactly one Gray-code bit flips, and its pattern-minus-inverse difference changes
    sign: linear interpolation of that difference puts the projector's column boundary
    ``c + 1/2`` at a sub-pixel position along the camera row. Each pixel's column is then
    interpolated between the boundaries before and after it in its run (a stretch of the row
    decoded without a jump of more than one column); a pixel with no boundary on one side keeps its
    whole-pixel column.

    Parameters
    ----------
    images : (n, h, w) array
        The Gray-code capture (the decoder's input).
    maps : GrayCodeMaps
        Its whole-pixel decoding.
    projector_size : (int, int)

    Returns
    -------
    column : (h, w) float64
        NaN where not ``maps.valid``.
    coord_std : (h, w) float32
        Predicted standard deviation of the column (projector pixels): from the image noise (the
        spread of pattern plus inverse over the bits, which should not vary) over the slope of the
        difference at the crossings; 0.5 for pixels that kept their whole-pixel column.
    interpolated : (h, w) bool
        Pixels whose column is sub-pixel.
    """
    layout = GrayCodeLayout(*projector_size)
    stack = np.asarray(images)
    h, w = maps.valid.shape
    nb = layout.n_col_bits
    f32 = np.float32
    valid2 = maps.valid
    col2 = maps.column.astype(np.int32)
    step2 = np.abs(np.diff(col2, axis=1))
    joined = valid2[:, :-1] & valid2[:, 1:]
    # pairs (i, i + 1) along rows, both decoded, one column apart: a boundary lies between them
    pairs = np.zeros((h, w), bool)
    pairs[:, :-1] = joined & (step2 == 1)
    i = np.flatnonzero(pairs)
    flat = stack.reshape(stack.shape[0], -1)
    col = col2.ravel()
    c0, c1 = col[i], col[i + 1]
    flip = gray_code(c0) ^ gray_code(c1)  # one bit: which image pair crosses here
    bit = nb - 1 - np.log2(flip).astype(np.int64)
    d0 = np.empty(len(i), f32)
    d1 = np.empty(len(i), f32)
    for b in np.unique(bit):
        sel = np.flatnonzero(bit == b)
        at = i[sel]
        d0[sel] = flat[2 * b, at].astype(f32) - flat[2 * b + 1, at]
        d1[sel] = flat[2 * b, at + 1].astype(f32) - flat[2 * b + 1, at + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = d0 / (d0 - d1)
    good = (t >= 0) & (t < 1)
    pairs.ravel()[i[~good]] = False
    i, t, c0, c1, d0, d1 = i[good], t[good], c0[good], c1[good], d0[good], d1[good]
    # noise of one image: pattern + inverse is the same light for every bit
    sums = flat[0:2 * nb:2, i].astype(f32) + flat[1:2 * nb:2, i]
    sigma_img = sums.std(axis=0) / f32(np.sqrt(2.0))
    sigma_t = sigma_img * f32(np.sqrt(2.0)) / np.abs(d0 - d1)
    pos = (i % w) + t  # camera column of the crossing
    bound = np.maximum(c0, c1) - 0.5  # projector column of the boundary
    # runs: stretches of a row decoded without gaps or jumps; a crossing belongs to its run
    run_start = np.ones((h, w), bool)
    run_start[:, 1:] = ~(joined & (step2 <= 1))
    run = np.cumsum(run_start.ravel(), dtype=np.int32)
    # crossings before pixel p are those of pairs (i, i + 1) with i < p: a running count, in the
    # order of the flattened image (rows one after the other), numbers them
    before = np.cumsum(pairs.ravel(), dtype=np.int32) - pairs.ravel()
    pix = np.flatnonzero(valid2)
    column = np.full(h * w, np.nan)
    std = np.full(h * w, np.inf, f32)
    column[pix] = col[pix]
    std[pix] = 0.5
    interpolated = np.zeros(h * w, bool)
    if len(i):
        nxt = before[pix]
        prev = nxt - 1
        ok = (prev >= 0) & (nxt < len(i))
        prev_c, nxt_c = np.clip(prev, 0, len(i) - 1), np.clip(nxt, 0, len(i) - 1)
        run_of_crossing = run[i]
        ok &= (run_of_crossing[prev_c] == run[pix]) & (run_of_crossing[nxt_c] == run[pix])
        span = pos[nxt_c] - pos[prev_c]
        ok &= span > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = ((pix % w) - pos[prev_c]) / span
            value = bound[prev_c] + frac * (bound[nxt_c] - bound[prev_c])
        ok &= np.abs(value - col[pix]) <= 0.5 + 1e-6  # never leave the whole-pixel decode's column
        sel = pix[ok]
        column[sel] = value[ok]
        slope = np.abs(bound[nxt_c] - bound[prev_c])[ok] / span[ok]
        std[sel] = np.maximum(sigma_t[prev_c][ok], sigma_t[nxt_c][ok]) * slope
        interpolated[sel] = True
    return column.reshape(h, w), std.reshape(h, w), interpolated.reshape(h, w)
