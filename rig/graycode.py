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
but for all pixels at once in numpy instead of one ``getProjPixel`` call per pixel. It also keeps,
per axis, which bit of a pixel is weak (``column_weak``, ``row_weak``).

:func:`subpixel_codes` then makes either axis sub-pixel from the zero crossings of pattern minus
inverse, each axis from its own bits: a pixel weak only in a row bit keeps its sub-pixel column,
and a pixel weak in the bit that flips between its neighbours (where the pattern and its inverse
cross) carries that crossing. Each coordinate gets its predicted standard deviation from the
intensity noise and the local slope of pattern minus inverse. The prediction covers the noise, not
the interpolation between camera samples: it holds (within 1.2x, ``tests/rig/test_graycode.py``)
where a projector pixel spans more than about 1.5 camera pixels, and is 3 to 4 times optimistic
where the camera samples the projector more coarsely than its pixels.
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


#: ``column_weak`` / ``row_weak`` values: every bit of the axis is strong, or two or more are weak.
NO_WEAK_BIT = -1
SEVERAL_WEAK_BITS = -2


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
    column_weak, row_weak : (h, w) int8, or None
        Per axis, which of its bits is weak (pattern and inverse closer than the white threshold):
        :data:`NO_WEAK_BIT` (-1) when none, the bit's index (0 = most significant) when exactly
        one, :data:`SEVERAL_WEAK_BITS` (-2) when more. ``row_weak`` is None without rows. The bit
        read from a weak pair is kept in ``column`` / ``row`` (its sign, however small).
    """

    column: np.ndarray
    row: np.ndarray
    valid: np.ndarray
    code_ok: np.ndarray
    lit: np.ndarray
    contrast: np.ndarray
    column_weak: np.ndarray | None = None
    row_weak: np.ndarray | None = None


#: What an operator is told when a Gray-code capture holds the wrong number of images.
ORDER_HINT = "pattern and inverse per bit, columns then rows, then white, then black"
#: The same for a columns-only recording.
COLUMNS_ORDER_HINT = "pattern and inverse per column bit, then white, then black"


def _pair_reader(stack, white_threshold):
    """``read(i)``: for the pattern/inverse pair at images ``i, i + 1``, the bit (pattern brighter)
    and whether the pair is weak (closer than the threshold), as bool maps, and the absolute
    difference (for the contrast map)."""
    if stack.dtype == np.uint8:
        import cv2  # saturating 8-bit arithmetic, vectorised and threaded

        thr = float(white_threshold)

        def read(i):
            a, b = stack[i], stack[i + 1]
            mag = cv2.absdiff(a, b)
            return a > b, mag < thr, mag

        return read
    # Signed differences in a type that cannot overflow: int32 for integers, float32 otherwise.
    work = np.int32 if np.issubdtype(stack.dtype, np.integer) else np.float32

    def read(i):
        diff = stack[i].astype(work) - stack[i + 1].astype(work)
        mag = np.abs(diff)
        return diff > 0, mag < white_threshold, mag

    return read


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
    shape = stack.shape[1:]
    read = _pair_reader(stack, white_threshold)
    contrast = None

    def decode_axis(first: int, n_bits: int):
        nonlocal contrast
        value = np.zeros(shape, dtype=np.int32)
        binary = np.zeros(shape, dtype=bool)
        weak_bit = np.full(shape, NO_WEAK_BIT, np.int8)
        n_weak = np.zeros(shape, np.uint8)
        for i in range(n_bits):
            bit, weak, mag = read(first + 2 * i)
            contrast = mag.copy() if contrast is None else np.minimum(contrast, mag, out=contrast)
            n_weak += weak
            np.copyto(weak_bit, np.int8(i), where=weak)
            # Gray to binary: b_i = b_(i-1) xor g_i, most significant bit first.
            np.logical_xor(binary, bit, out=binary)
            value |= binary.astype(np.int32) << (n_bits - 1 - i)
        weak_bit[n_weak > 1] = SEVERAL_WEAK_BITS
        return value, weak_bit

    column, column_weak = decode_axis(0, layout.n_col_bits)
    code_ok = (column_weak == NO_WEAK_BIT) & (column < width)
    if rows:
        row, row_weak = decode_axis(2 * layout.n_col_bits, layout.n_row_bits)
        code_ok &= (row_weak == NO_WEAK_BIT) & (row < height)
    else:
        row, row_weak = np.zeros(shape, np.int32), None
    if white_black:
        if stack.dtype == np.uint8:
            import cv2

            lit = cv2.absdiff(stack[n_patterns], stack[n_patterns + 1]) > black_threshold
        else:
            work = np.int32 if np.issubdtype(stack.dtype, np.integer) else np.float32
            lit = np.abs(stack[n_patterns].astype(work) - stack[n_patterns + 1].astype(work)) > black_threshold
    else:
        lit = np.ones(shape, dtype=bool)
    return GrayCodeMaps(column=column, row=row, valid=code_ok & lit, code_ok=code_ok, lit=lit,
                        contrast=contrast.astype(np.float32), column_weak=column_weak, row_weak=row_weak)


@dataclass(frozen=True)
class SubpixelCodes:
    """Sub-pixel projector coordinates of one axis (:func:`subpixel_codes`).

    Attributes
    ----------
    value : (h, w) float64
        Projector column (or row), pixel centres at whole numbers; NaN where not ``decoded``.
    std : (h, w) float32
        Its predicted standard deviation, projector pixels (inf where not ``decoded``): from the
        crossings' noise and their spread about their neighbours' line where interpolated,
        sqrt((1 + f^2) / 12) where the whole-pixel code is kept (uniform within the projector pixel
        and within the camera pixel's footprint of f projector pixels).
    interpolated : (h, w) bool
        Pixels whose coordinate lies between two crossings of their run (sub-pixel).
    decoded : (h, w) bool
        Pixels with a coordinate on this axis: lit, and every bit of the axis strong, or one bit
        weak where the crossings around the pixel say which way it reads.
    direction : str
        The camera axis the crossings were found along, ``"x"`` (along camera rows) or ``"y"``.
    """

    value: np.ndarray
    std: np.ndarray
    interpolated: np.ndarray
    decoded: np.ndarray
    direction: str


#: Largest number of pixels with one weak bit between two strong pixels of a run.
MAX_WEAK_RUN = 3


def sum_noise_model(images, n_pairs: int, pixels) -> tuple:
    """The image noise of a Gray-code capture from the pattern + inverse sums, which should not vary.

    Pattern plus inverse is the same light for every bit (white), so its spread over the bits is
    noise: fitted over ``pixels`` as ``var(pattern + inverse) = alpha + beta (pattern + inverse)``
    (read plus shot noise), which is also the variance of pattern minus inverse.

    Parameters
    ----------
    images : (n, h, w) array
    n_pairs : int
        Pattern/inverse pairs at the start of the capture (all bits of all axes).
    pixels : (m,) int
        Flat indices of the pixels to fit over (strong and lit ones).

    Returns
    -------
    (alpha, beta) : (float, float)
    """
    pixels = np.asarray(pixels)
    if pixels.size > 60_000:
        pixels = pixels[:: pixels.size // 60_000 + 1]
    if pixels.size < 10 or n_pairs < 2:
        return 0.0, 0.0
    flat = np.asarray(images).reshape(len(images), -1)
    sums = flat[0:2 * n_pairs:2, pixels].astype(np.float64) + flat[1:2 * n_pairs:2, pixels]
    mean, var = sums.mean(axis=0), sums.var(axis=0, ddof=1)
    M = np.stack([np.ones_like(mean), mean], axis=1)
    (alpha, beta), *_ = np.linalg.lstsq(M, var, rcond=None)
    if alpha < 0 or beta < 0:  # keep the model physical
        if beta < 0:
            alpha, beta = float(np.mean(var)), 0.0
        else:
            alpha, beta = 0.0, float(np.sum(var * mean) / np.sum(mean * mean))
    return float(alpha), float(beta)


#: Crossings sampled to measure their spread beyond the noise (:func:`crossing_excess_variance`).
EXCESS_SAMPLE = 10_000
#: How far past a run's outer crossings its pixels are extrapolated: pixels, and intervals.
EXTRAPOLATE_PIXELS = 2
EXTRAPOLATE_REACH = 1.0
#: Fewest crossings per bin of sub-sample position for :func:`unlock_crossings` to trust its histogram.
MIN_CROSSINGS_PER_BIN = 200
#: Bins of the sub-sample position's histogram (at most).
UNLOCK_BINS = 32


def crossing_excess_variance(pos, sigma_pos, bound, run, *, half_window: int = 24):
    """The crossings' spread beyond their predicted noise, from how far each lies off the curve
    through its run's neighbours (camera pixels squared, one figure for the capture's axis).

    Over a few dozen neighbouring boundaries a smooth surface maps projector coordinates to camera
    positions along a line as a gentle curve; what the crossings scatter about it more than their
    noise predicts is the interpolation's own error (the sampling and blur of the edge between two
    camera samples, what :func:`unlock_crossings` leaves). Each crossing's offset from the
    least-squares quadratic through the crossings within ``half_window`` of it in its run (itself
    included, its leverage accounted for) is compared with its predicted variance; the excess is
    the added variance that makes the median of the squared ratios that of a unit normal's
    (0.455), robust to the few that a depth step or a wrong code throws off. Measured on the
    simulated chessboards: 0.021 to 0.023 camera px at 0.5 m (the crossings err by 0.034 to 0.038
    after unlocking, against 0.019 to 0.024 from the noise), 0.003 to 0.004 at 3.6 m (0.019 against
    0.019). A bias that stays alike over the whole window (a camera pixel spanning exactly a
    projector pixel) is not seen.

    Parameters
    ----------
    pos : (n,) float64
        Crossings in line order (camera pixels along the lines laid end to end).
    sigma_pos : (n,) float32
    bound : (n,) float64
        The projector boundary of each.
    run : (n,) int
        The run each belongs to (neighbours of other runs are not used).

    Returns
    -------
    float
        The excess variance, >= 0.
    """
    n = pos.size
    if n < 50:
        return 0.0
    # one figure for the axis: a sample of the crossings is enough to tell (as their centres)
    centre = np.arange(0, n, max(1, n // EXCESS_SAMPLE))
    x_c, y_c, run_c = bound[centre].astype(np.float64), pos[centre].astype(np.float64), run[centre]
    sigma_pos = sigma_pos[centre]
    # sums of x^0..x^4 and y x^0..x^2 over each crossing's neighbours, x its boundary's offset
    # (all the neighbours at once: (m, 2 half_window + 1) gathers)
    idx = centre[:, None] + np.arange(-half_window, half_window + 1)[None, :]
    use = (idx >= 0) & (idx < n)
    idx = np.clip(idx, 0, n - 1)
    use &= run[idx] == run_c[:, None]
    x = np.where(use, bound[idx] - x_c[:, None], 0.0)
    y = np.where(use, pos[idx] - y_c[:, None], 0.0)  # offsets: no line's start in the sums
    x2 = x * x
    Sx = np.stack([use.sum(axis=1, dtype=np.float64), x.sum(axis=1), x2.sum(axis=1), (x2 * x).sum(axis=1),
                   (x2 * x2).sum(axis=1)])
    Sy = np.stack([y.sum(axis=1), (x * y).sum(axis=1), (x2 * y).sum(axis=1)])
    # a quadratic (the mapping's curvature over the window) fitted by least squares: its value and
    # the crossing's leverage at x = 0, from the first row of the 3 x 3 normal matrix's inverse
    # (cofactors of the Hankel matrix of the sums)
    s0, s1, s2, s3, s4 = Sx
    c0, c1, c2 = s2 * s4 - s3 * s3, s2 * s3 - s1 * s4, s1 * s3 - s2 * s2
    det = s0 * c0 + s1 * c1 + s2 * c2
    good = (s0 >= half_window + 4) & (np.abs(det) > 1e-9 * np.maximum(s4 * s2 * s0, 1e-30))
    if good.sum() < 50:
        return 0.0
    det = det[good]
    at_self = (c0[good] * Sy[0, good] + c1[good] * Sy[1, good] + c2[good] * Sy[2, good]) / det
    leverage = c0[good] / det
    sigma_pos = sigma_pos[good]
    ok = leverage < 0.5
    at_self, leverage, sigma_pos = at_self[ok], leverage[ok], sigma_pos[ok]
    if at_self.size < 50:
        return 0.0
    resid2 = at_self ** 2 / (1 - leverage)  # the crossing's own offset is 0
    v = sigma_pos.astype(np.float64) ** 2
    finite = np.isfinite(resid2) & (v > 0) & np.isfinite(v)
    if finite.sum() < 50:
        return 0.0
    resid2, v = resid2[finite], v[finite]
    target = 0.455  # median of a chi-square of one degree of freedom
    if np.median(resid2 / v) <= target:
        return 0.0
    lo, hi = 0.0, float(np.median(resid2))
    for _ in range(30):  # to a billionth of the residuals' median
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.median(resid2 / (v + mid)) > target else (lo, mid)
    return 0.5 * (lo + hi)


def unlock_crossings(pos, sigma_pos):
    """Undo the pull of linearly interpolated crossings towards the middle between two samples.

    A crossing interpolated linearly between two camera samples of a sharp edge (a camera pixel
    spanning about a projector pixel or more, little defocus) lands near the middle between them
    whatever its true place: the found sub-sample positions crowd round 0.5 ("pixel locking";
    measured on the simulated chessboards at 0.5 m, 1.07 projector px per camera px, twice as many
    found in the middle tenth as on average, and errors of 0.074 camera px RMS against the 0.018
    the noise predicts). Over a surface the true sub-sample positions are spread evenly, so the
    found ones' cumulative histogram maps each to its true place (histogram equalisation, measured
    from the capture itself: no model of the blur or the sampling). The noise is stretched by the
    same map's slope.

    Parameters
    ----------
    pos : (n,) float64
        Crossings' positions along the lines, camera pixels (sample centres at whole numbers).
    sigma_pos : (n,) float32
        Their predicted standard deviations from the intensity noise.

    Returns
    -------
    pos, sigma_pos : (n,) float64, (n,) float32
        New arrays; the inputs unchanged when there are too few crossings to tell.
    """
    n_bins = min(UNLOCK_BINS, pos.size // MIN_CROSSINGS_PER_BIN)
    if n_bins < 8:
        return pos, sigma_pos
    whole = np.floor(pos)
    frac = pos - whole
    sample = frac if frac.size <= 400_000 else frac[:: frac.size // 400_000 + 1]
    grid = np.linspace(0.0, 1.0, n_bins + 1)
    cdf = np.searchsorted(np.sort(sample), grid).astype(np.float64) / sample.size
    cdf[0], cdf[-1] = 0.0, 1.0
    slope = np.diff(cdf) * n_bins  # the map's slope per bin
    k = np.minimum((frac * n_bins).astype(np.int64), n_bins - 1)
    unlocked = whole + cdf[k] + slope[k] * (frac - grid[k])
    return unlocked, (sigma_pos * slope[k]).astype(np.float32)


def _transposed(a):
    """A C-contiguous transpose of a 2-D map: OpenCV's blocked transpose where it takes the type
    (two to three times numpy's strided copy of a whole frame), numpy's otherwise."""
    import cv2

    if a.dtype == bool:
        return cv2.transpose(a.view(np.uint8)).view(bool)
    if a.dtype in (np.uint8, np.int8, np.uint16, np.int16, np.int32, np.float32, np.float64):
        return cv2.transpose(a)
    return np.ascontiguousarray(a.T)


def subpixel_codes(images, maps: GrayCodeMaps, projector_size, axis: str = "columns", *,
                   direction: str | None = None, noise_model=None, max_weak_run: int = MAX_WEAK_RUN) -> SubpixelCodes:
    """Sub-pixel projector columns (or rows) from the crossings of each bit's pattern and inverse.

    Along a camera line, between two pixels whose codes on this axis are ``c`` and ``c + 1``,
    exactly one Gray-code bit flips, and its pattern-minus-inverse difference changes sign: where
    it crosses zero (linear interpolation between the samples) the projector's boundary
    ``c + 1/2`` lies. Each pixel's coordinate is then interpolated between the crossings before and
    after it in its run; a pixel with no crossing on one side keeps its whole-pixel code.

    Only the axis's own bits count: a pixel weak in a bit of the other axis is as good here as any.
    A run is a stretch of a line whose strong pixels (every bit of the axis strong) step by at most
    two codes (two neighbouring boundaries never flip the same bit), with up to ``max_weak_run``
    pixels between two of them that have exactly one weak bit and may read as a code between theirs
    (one of the two codes their weak bit allows). A pixel weak in the bit that flips there is where
    the pattern and its inverse cross: it carries the crossing, which is found from that bit's signs
    along the whole stretch, and takes its coordinate from it.

    Parameters
    ----------
    images : (n, h, w) array
        The Gray-code capture (the decoder's input).
    maps : GrayCodeMaps
        Its whole-pixel decoding (with ``column_weak`` / ``row_weak``), over ``projector_size``.
    projector_size : (int, int)
        The size the capture was decoded for.
    axis : {"columns", "rows"}
    direction : {"x", "y"}, optional
        The camera axis to find crossings along; by default the one along which the code steps
        most often (x for columns and y for rows on an upright rig).
    noise_model : (float, float), optional
        ``(alpha, beta)`` of :func:`sum_noise_model`; measured from the capture by default.
    max_weak_run : int

    Returns
    -------
    SubpixelCodes
    """
    layout = GrayCodeLayout(*projector_size)
    stack = np.asarray(images)
    if axis == "columns":
        code_img, weak_img, nb, first, length = maps.column, maps.column_weak, layout.n_col_bits, 0, layout.width
    elif axis == "rows":
        if maps.row_weak is None:
            raise InputError("the Gray-code decoding has no rows to make sub-pixel")
        code_img, weak_img, nb = maps.row, maps.row_weak, layout.n_row_bits
        first, length = 2 * layout.n_col_bits, layout.height
    else:
        raise InputError(f"axis must be 'columns' or 'rows', got {axis!r}")
    if weak_img is None:
        raise InputError("the Gray-code maps lack the weak-bit maps (decode them with rig.graycode.decode_graycode)")
    h, w = code_img.shape
    f32 = np.float32
    code_img = code_img.astype(np.int32, copy=False)
    strong_img = maps.lit & (weak_img == NO_WEAK_BIT) & (code_img < length)
    single_img = maps.lit & (weak_img >= 0)
    if direction is None:
        s_, c_ = strong_img[::4, ::4], code_img[::4, ::4]  # a sample of the image is enough to tell
        steps_x = np.count_nonzero(s_[:, 1:] & s_[:, :-1] & (np.diff(c_, axis=1) != 0))
        steps_y = np.count_nonzero(s_[1:] & s_[:-1] & (np.diff(c_, axis=0) != 0))
        direction = "x" if steps_x >= steps_y else "y"
    if direction not in ("x", "y"):
        raise InputError(f"direction must be 'x' or 'y', got {direction!r}")
    # Lines laid end to end: camera rows for "x", camera columns for "y" (transposed copies).
    if direction == "x":
        n_line = w

        def lines(a):
            return np.ascontiguousarray(a).ravel()

        def to_image(q):
            return q
    else:
        n_line = h

        def lines(a):
            return _transposed(np.ascontiguousarray(a)).ravel()

        def to_image(q):
            return (q % h) * w + q // h

    code = lines(code_img)
    strong = lines(strong_img)
    single = lines(single_img)
    weak = lines(weak_img)
    flat = stack.reshape(stack.shape[0], -1)
    if noise_model is None:
        n_pairs = layout.n_col_bits + (layout.n_row_bits if maps.row_weak is not None else 0)
        n_pairs = min(n_pairs, stack.shape[0] // 2)
        noise_model = sum_noise_model(stack, n_pairs, np.flatnonzero(maps.lit & (maps.contrast > 0)))
    alpha, beta = (f32(v) for v in noise_model)

    # The other code a pixel with one weak bit may have: toggling Gray bit k toggles binary bits k..0.
    alt = code.copy()
    si = np.flatnonzero(single)
    alt[si] = code[si] ^ ((np.int32(2) << (nb - 1 - weak[si].astype(np.int32))) - 1)

    # Brackets: consecutive strong pixels p < r of a line with at most max_weak_run pixels between,
    # every one of them with a single weak bit.
    g = np.flatnonzero(strong).astype(np.int32)  # int32: half the memory traffic of the default
    p, r = g[:-1], g[1:]
    gap = r - p
    line_of = g // n_line
    ok = (line_of[:-1] == line_of[1:]) & (gap <= max_weak_run + 1)
    not_single = np.cumsum(~single, dtype=np.int32)
    ok &= not_single[r - 1] - not_single[p] == 0
    cp, cr = code[p], code[r]
    dc = cr - cp
    # Up to two codes apart: two neighbouring boundaries never flip the same bit, so each one's
    # crossing is still found from its own bit's sign along the bracket (a pixel between them may
    # be weak in either; or the camera samples the projector more coarsely than its pixels).
    ok &= np.abs(dc) <= 2
    c_min, c_max = np.minimum(cp, cr), np.maximum(cp, cr)
    spanning = np.flatnonzero(ok & (gap > 1))  # the brackets with weak pixels between
    for j in range(1, max_weak_run + 1):
        sel = spanning[gap[spanning] > j]
        q = p[sel] + j
        lo_s, hi_s = c_min[sel], c_max[sel]
        fits = ((code[q] >= lo_s) & (code[q] <= hi_s)) | ((alt[q] >= lo_s) & (alt[q] <= hi_s))
        ok[sel[~fits]] = False
    # runs: a bracket that fails starts a new run at its right end
    run_of_strong = np.cumsum(np.concatenate([[True], ~ok]), dtype=np.int32)

    # crossings: one per boundary of the brackets of valid runs (the second of a bracket two codes
    # apart is that from cp + 1 to cr), taken bit by bit (the samples of one bit come from one pair
    # of images: gathers from two contiguous images)
    one = np.flatnonzero(ok & (dc != 0))
    two = one[np.abs(dc[one]) == 2]
    cb = np.concatenate([one, two])
    step = np.sign(dc[cb]).astype(np.int32)
    second = np.arange(cb.size) >= one.size
    x_from = np.where(second, cp[cb] + step, cp[cb])
    x_to = np.where(second, cr[cb], cp[cb] + step)
    flip = (x_from ^ (x_from >> 1)) ^ (x_to ^ (x_to >> 1))  # the Gray codes' one differing bit
    bit = (nb - 1 - np.log2(flip).astype(np.int64)).astype(np.uint8)
    bound_concat = np.minimum(x_from, x_to) + 0.5  # projector coordinate of the boundary
    cb_concat = cb
    order_key = 2 * cb + second  # along the lines: by bracket, first before second
    by_bit = np.argsort(bit, kind="stable")
    cb, bit, flip = cb[by_bit], bit[by_bit], flip[by_bit]
    edges = np.searchsorted(bit, np.arange(nb + 1))
    bp, bg = p[cb], gap[cb]
    n_cross = len(cb)
    # the first two samples of every bracket (p and the pixel after it), one bit at a time
    D = np.empty((2, n_cross), f32)  # pattern minus inverse, made positive on p's side
    Ssum = np.empty((2, n_cross), f32)  # pattern plus inverse
    for b in range(nb):
        part = slice(edges[b], edges[b + 1])
        if edges[b] == edges[b + 1]:
            continue
        pattern, inverse = flat[first + 2 * b], flat[first + 2 * b + 1]
        for j in (0, 1):
            at = to_image(bp[part] + j)
            pat, inv = pattern[at].astype(f32), inverse[at].astype(f32)
            D[j, part] = pat - inv
            Ssum[j, part] = pat + inv
    cpb = cp[cb]
    sign = np.where(((cpb ^ (cpb >> 1)) & flip) != 0, f32(1), f32(-1))
    D *= sign
    # Where the difference changes sign. Between two strong pixels it is positive at p and
    # negative at r: the crossing is interpolated. Across weak pixels: the length of the bracket
    # on p's side of zero (for a monotone difference exactly the interpolated crossing; noise in
    # the weak samples averages out).
    with np.errstate(divide="ignore", invalid="ignore"):
        along = (D[0] / (D[0] - D[1])).astype(np.float64)
    t = along.astype(f32)
    d0, d1, s0, s1 = D[0], D[1], Ssum[0], Ssum[1]
    longer = np.flatnonzero(bg > 1)
    if longer.size:
        bg_l = bg[longer]
        Dl = np.empty((max_weak_run + 2, longer.size), f32)
        Sl = np.empty((max_weak_run + 2, longer.size), f32)
        Dl[:2], Sl[:2] = D[:, longer], Ssum[:, longer]
        for j in range(2, max_weak_run + 2):
            Dl[j], Sl[j] = Dl[j - 1], Sl[j - 1]  # past its end a bracket repeats its last sample
            sel = np.flatnonzero(bg_l >= j)
            if sel.size:
                at = to_image(bp[longer[sel]] + j)
                image_of = first + 2 * bit[longer[sel]].astype(np.int64)
                pat, inv = flat[image_of, at].astype(f32), flat[image_of + 1, at].astype(f32)
                Dl[j, sel] = (pat - inv) * sign[longer[sel]]
                Sl[j, sel] = pat + inv
        a, b = Dl[:-1], Dl[1:]
        with np.errstate(divide="ignore", invalid="ignore"):
            part = np.where(a > 0, np.where(b > 0, f32(1), a / (a - b)), np.where(b > 0, b / (b - a), f32(0)))
        along_l = part.sum(axis=0, dtype=np.float64)
        k = np.minimum(along_l.astype(np.int64), bg_l - 1)  # the interval the crossing lies in
        cl = np.arange(longer.size)
        along[longer] = along_l
        t[longer] = along_l - k
        d0[longer], d1[longer], s0[longer], s1[longer] = Dl[k, cl], Dl[k + 1, cl], Sl[k, cl], Sl[k + 1, cl]
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.sqrt((1 - t) ** 2 * (alpha + beta * s0) + t ** 2 * (alpha + beta * s1)) / np.abs(d0 - d1)
    # back to the order along the lines: brackets in order, a bracket's first crossing before its second
    merge = np.argsort(order_key, kind="stable") if two.size else None  # two sorted runs: linear

    def in_line_order(values_by_bit):
        out = np.empty_like(values_by_bit)
        out[by_bit] = values_by_bit
        return out if merge is None else out[merge]

    pos = in_line_order(bp + along)  # line position of each crossing
    sigma_pos = in_line_order(sigma)
    pos, sigma_pos = unlock_crossings(pos, sigma_pos)
    bound = bound_concat if merge is None else bound_concat[merge]
    cross_bracket = cb_concat if merge is None else cb_concat[merge]
    run_of_cross = run_of_strong[cross_bracket]
    excess = crossing_excess_variance(pos, sigma_pos, bound, run_of_cross)
    if excess > 0:
        sigma_pos = np.sqrt(sigma_pos * sigma_pos + f32(excess))
    cols = np.arange(n_cross, dtype=np.int32)
    # the two crossings of one bracket found the wrong way round (noise): both at their middle
    pair = np.flatnonzero(cross_bracket[1:] == cross_bracket[:-1])
    swapped = pair[pos[pair + 1] < pos[pair]]
    pos[swapped] = pos[swapped + 1] = (pos[swapped] + pos[swapped + 1]) / 2

    # the pixels with a coordinate: strong ones, and the weak ones inside valid brackets, with the
    # codes they may have (lo..hi) and the whole-pixel code they keep without two crossings
    whole = np.full(code.size, -1, np.int32)
    lo = np.empty(code.size, f32)
    hi = np.empty(code.size, f32)
    whole[g] = code[g]
    lo[g] = code[g]
    hi[g] = code[g]
    first_cross = np.full(len(p), -1, np.int32)  # each bracket's first crossing (its second follows)
    is_first = np.ones(n_cross, bool)
    is_first[1:] = cross_bracket[1:] != cross_bracket[:-1]
    first_cross[cross_bracket[is_first]] = cols[is_first]
    spanning = spanning[ok[spanning]]
    for j in range(1, max_weak_run + 1):
        sel = spanning[gap[spanning] > j]
        q = p[sel] + j
        lo[q] = c_min[sel]
        hi[q] = c_max[sel]
        # the code of the pixel's side: cp before the first crossing, one step on past each
        xc = first_cross[sel]
        has_x = xc >= 0
        xc = np.maximum(xc, 0)
        steps = has_x & (q >= pos[xc])
        two_x = has_x & (np.abs(dc[sel]) == 2)
        steps = steps.astype(np.int32) + (two_x & (q >= pos[np.minimum(xc + 1, n_cross - 1)]))
        whole[q] = cp[sel] + np.sign(dc[sel]).astype(np.int32) * steps
    has = whole >= 0
    out_value = np.where(has, whole, np.nan)
    out_std = np.where(has, f32(1 / np.sqrt(12)), f32(np.inf))  # a whole pixel: uniform within it
    out_interp = np.zeros(code.size, bool)
    if n_cross >= 2:
        # the pixels between crossings c and c + 1 of one run (at or after the first, before the
        # second): a stretch of the line each, every one of them with a code
        span = np.diff(pos)
        usable = (run_of_cross[:-1] == run_of_cross[1:]) & (span > 0)
        start = np.ceil(pos[:-1]).astype(np.int64)
        counts = np.where(usable, np.ceil(pos[1:]).astype(np.int64) - start, 0)
        c = np.repeat(np.arange(n_cross - 1, dtype=np.int32), counts)
        q = np.arange(c.size, dtype=np.int32) + np.repeat((start - (np.cumsum(counts) - counts)).astype(np.int32), counts)
        # per interval, in float32 and line-local terms (a pixel's offset from the interval's first)
        inv_span = np.where(usable, 1 / np.where(usable, span, 1.0), 0).astype(f32)
        lead = (start - pos[:-1]).astype(f32)  # first pixel's distance past the crossing, [0, 1)
        start32 = start.astype(np.int32)
        lam = ((q - start32[c]).astype(f32) + lead[c]) * inv_span[c]
        dbound = (bound[1:] - bound[:-1]).astype(f32)
        inter = bound[:-1].astype(f32)[c] + lam * dbound[c]
        # never leave the codes the pixel may have
        fits = (inter >= lo[q] - f32(0.5 + 1e-3)) & (inter <= hi[q] + f32(0.5 + 1e-3))
        scale = np.abs(dbound) * inv_span
        var0, var1 = sigma_pos[:-1] ** 2, sigma_pos[1:] ** 2
        with np.errstate(invalid="ignore"):
            std = scale[c] * np.sqrt((1 - lam) ** 2 * var0[c] + lam * lam * var1[c])
        q = q[fits]
        out_value[q] = inter[fits]
        out_std[q] = std[fits]
        out_interp[q] = True
        # A run's end pixels, before its first crossing or past its last (the edge of a printed square,
        # a shadow), from the line through the two crossings nearest them, continued by up to
        # EXTRAPOLATE_REACH of their interval: a whole-pixel code there errs by more than 1 / sqrt(12)
        # where a camera pixel spans about a projector pixel (0.37 px measured on the simulated
        # chessboard at 0.5 m).
        k_all = np.flatnonzero(usable)
        before = np.concatenate([[False], usable[:-1]])[k_all]  # the interval before is of the run too
        after = np.concatenate([usable[1:], [False]])[k_all]
        ends = [(k_all[~before], np.ceil(pos[k_all[~before]]).astype(np.int64) - 1, -1),
                (k_all[~after], np.ceil(pos[k_all[~after] + 1]).astype(np.int64), 1)]
        for k_end, q0, way in ends:
            for j in range(EXTRAPOLATE_PIXELS):
                q = q0 + way * j
                at = pos[k_end] if way < 0 else pos[k_end + 1]
                near = (np.abs(q - at) <= EXTRAPOLATE_REACH * span[k_end]) & (q >= 0) & (q < code.size)
                near &= (q // n_line) == (np.floor(at).astype(np.int64) // n_line)
                kk, q = k_end[near], q[near]
                near = has[q] & ~out_interp[q]
                kk, q = kk[near], q[near]
                lam = ((q - pos[kk]) / span[kk]).astype(f32)
                value = bound[kk].astype(f32) + lam * dbound[kk]
                fits = (value >= lo[q] - f32(0.5 + 1e-3)) & (value <= hi[q] + f32(0.5 + 1e-3))
                std = scale[kk] * np.sqrt((1 - lam) ** 2 * var0[kk] + lam * lam * var1[kk])
                q = q[fits]
                out_value[q] = value[fits]
                out_std[q] = std[fits]
                out_interp[q] = True
        # A whole-pixel code is that of some point of the camera pixel's footprint on the projector,
        # not of its centre: at a run's end (a colour edge, a shadow) the light it read may come
        # from anywhere in it. Uniform within the code's pixel and within the footprint (f
        # projector pixels along the line, the median spacing of the crossings): (1 + f^2) / 12.
        f_px = np.abs(dbound[usable]) * inv_span[usable]
        if f_px.size:
            f_px = float(np.median(f_px[:: f_px.size // 20_000 + 1]))
            out_std[has & ~out_interp] = f32(np.sqrt((1 + f_px * f_px) / 12))
    shape = (h, w) if direction == "x" else (w, h)

    def image(a):
        a = a.reshape(shape)
        return a if direction == "x" else _transposed(a)

    return SubpixelCodes(value=image(out_value), std=image(out_std), interpolated=image(out_interp),
                         decoded=image(has), direction=direction)


def subpixel_columns(images, maps: GrayCodeMaps, projector_size):
    """Sub-pixel projector columns (:func:`subpixel_codes` on the columns), as
    ``(column, coord_std, interpolated)`` maps: NaN, inf and False where the column is not decoded."""
    sub = subpixel_codes(images, maps, projector_size, "columns")
    return sub.value, sub.std, sub.interpolated
