"""Decode an N-step, multi-frequency phase-shifting capture to projector coordinates per camera pixel.

All work is vectorised over pixels (float32 where precision allows). For each level the N images
give, per pixel, the mean ``A``, the modulation ``B`` and the wrapped phase ``phi``:

    S = sum_k I_k sin(delta_k),  C = sum_k I_k cos(delta_k),  phi = atan2(S, C),  B = 2 |(S, C)| / N

Levels are unwrapped coarse to fine (temporal unwrapping): the coarser absolute phase, scaled by the
period ratio, picks the fringe order of the finer one; where the two disagree by more than
``unwrap_tolerance * pi`` the pixel is an unwrap failure and is masked.

What remains of the projector's non-linearity after gamma pre-correction shows up as a phase error
periodic in ``N phi``. It is measured from the capture itself (the coarser level, scaled, is an
unbiased reference once averaged over its fringe orders) as a short Fourier series in ``N phi`` and
subtracted: no model of gamma or defocus is assumed.

The intensity noise is estimated from the residual of the N-step fit (``N - 3`` degrees of freedom per
level and pixel; for ``N = 3`` from the disagreement between levels), fitted as ``sigma^2 = a + b A``
(read plus shot noise), and turned into the phase noise ``sqrt(2 / N) sigma / B``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from geometry.errors import InputError

from .image_stack import as_image_stack
from .patterns import PhaseShiftSequence, coords_of

TWO_PI = 2 * np.pi


@dataclass(frozen=True, eq=False)
class PhaseMaps:
    """Per-camera-pixel decoding result (all maps ``(h, w)`` unless noted).

    Attributes
    ----------
    column : float64
        Projector column (pixel centres at integers), NaN where not ``valid``, and NaN everywhere
        when the sequence has no columns (rows only: ``stats["axes"]`` says which it has).
    row : float64 or None
        Projector row when the sequence has rows, NaN where not ``valid``.
    valid : bool
        Decoded on every axis the sequence has and not masked.
    mean : float32
        Mean intensity over all images (the texture), image units.
    modulation : float32
        Modulation ``B`` of the finest level of the first axis (columns, or rows for a rows-only
        sequence), image units.
    quality : float32
        Modulation-to-noise ratio ``B / sigma(A)`` of that level; 0 where invalid.
    coord_std : float32
        Predicted standard deviation of ``column`` in projector pixels (inf where invalid, and
        everywhere without columns).
    masks : dict of str -> bool
        ``shadow`` (no projector light), ``low_modulation``, ``saturated``, ``unwrap_failure``,
        ``out_of_range`` (decoded outside the projector).
    wrapped : dict of str -> (levels, h, w) float32
        Wrapped phase of each level, per axis (``"columns"``, ``"rows"``); only with ``full_maps``.
    level_modulation : dict of str -> (levels, h, w) float32
        Only with ``full_maps``.
    noise_sigma : float
        Estimated intensity noise (RMS over valid pixels), image units.
    phase_noise : float
        Estimated phase noise of the finest level of the first axis (RMS over valid pixels), radians.
    noise_model : (float, float)
        ``(a, b)`` of the fitted ``sigma^2 = a + b A``.
    stats : dict
        JSON-able figures: pixel counts, valid fraction, unwrap failures, compensation applied;
        ``axes`` (the axes decoded, ``["columns"]``, ``["rows"]`` or both), ``column_quantum`` /
        ``row_quantum`` per axis decoded (1 for whole-pixel codes, 0 for sub-pixel).
    row_std : float32 or None
        Predicted standard deviation of ``row`` in projector pixels (inf where invalid); None when the sequence has no rows.
    """

    column: np.ndarray
    row: np.ndarray | None
    valid: np.ndarray
    mean: np.ndarray
    modulation: np.ndarray
    quality: np.ndarray
    coord_std: np.ndarray
    masks: dict
    wrapped: dict
    level_modulation: dict
    noise_sigma: float
    phase_noise: float
    noise_model: tuple
    stats: dict = field(default_factory=dict)
    row_std: np.ndarray | None = None


def full_scale_of(dtype) -> float | None:
    """Saturation level implied by an image type: 255 for uint8, 65535 for uint16, None for floats."""
    dtype = np.dtype(dtype)
    if np.issubdtype(dtype, np.integer):
        return float(np.iinfo(dtype).max)
    return None


def _level_sums(stack, idx, shifts):
    """S, C, mean, residual sum of squares and max of the N images of one level."""
    n = len(idx)
    f32 = np.float32
    ims = [stack[i] for i in idx]
    if n == 4:
        i0, i1, i2, i3 = (im.astype(f32) for im in ims)
        S = i1 - i3
        C = i0 - i2
        A = (i0 + i1 + i2 + i3) * f32(0.25)
        nyq = i0 - i1 + i2 - i3
        rss = nyq * nyq * f32(0.25)
    else:
        sin_d, cos_d = np.sin(shifts).astype(f32), np.cos(shifts).astype(f32)
        S = np.zeros(ims[0].shape, f32)
        C = np.zeros(ims[0].shape, f32)
        T = np.zeros(ims[0].shape, f32)
        for k, im in enumerate(ims):
            x = im.astype(f32)
            S += sin_d[k] * x
            C += cos_d[k] * x
            T += x
        A = T / f32(n)
        rss = None
        if n > 3:
            rss = np.zeros_like(S)
            g = f32(2.0 / n)
            for k, im in enumerate(ims):
                r = im.astype(f32) - A - g * (C * cos_d[k] + S * sin_d[k])
                rss += r * r
    vmax = ims[0].copy()
    for im in ims[1:]:
        np.maximum(vmax, im, out=vmax)
    return S, C, A, rss, vmax


def _fit_periodic_error(phi, err, n_steps, harmonics=1):
    """Least-squares ``err ~ sum_m a_m cos(m N phi) + b_m sin(m N phi)``; returns the coefficients."""
    cols = []
    for m in range(1, harmonics + 1):
        cols += [np.cos(m * n_steps * phi), np.sin(m * n_steps * phi)]
    M = np.stack(cols, axis=1).astype(np.float64)
    coef, *_ = np.linalg.lstsq(M, err.astype(np.float64), rcond=None)
    return coef


def _eval_periodic(phi, coef, n_steps):
    out = np.zeros(phi.shape, np.float32)
    for j, m in enumerate(range(1, len(coef) // 2 + 1)):
        arg = m * n_steps * phi
        out += np.float32(coef[2 * j]) * np.cos(arg) + np.float32(coef[2 * j + 1]) * np.sin(arg)
    return out


def fit_noise(mean, var, modulation, valid, steps):
    """The intensity noise model ``sigma^2 = a + b A`` (read plus shot noise) of a phase capture.

    Parameters
    ----------
    mean, var, modulation : (m,) float32
        Per pixel: the mean intensity ``A``, the variance estimate from the fit residual, and the
        modulation ``B`` of the finest level.
    valid : (m,) bool
        The pixels to fit over.
    steps : int
        Phase steps ``N``.

    Returns
    -------
    (a, b) : (float, float)
    noise_sigma : float
        RMS intensity noise over the valid pixels (NaN with fewer than 10).
    phase_noise : float
        RMS phase noise ``sqrt(2 / N) sigma / B`` over the valid pixels, radians.
    snr : (m,) float32
        ``B / sigma_model(A)`` per pixel.
    """
    sel = np.flatnonzero(valid)
    if sel.size >= 10:
        if sel.size > 100_000:
            sel = sel[:: sel.size // 100_000 + 1]
        a_s = mean[sel].astype(np.float64)
        v_s = var[sel].astype(np.float64)
        M = np.stack([np.ones_like(a_s), a_s], axis=1)
        (a0, b0), *_ = np.linalg.lstsq(M, v_s, rcond=None)
        if a0 < 0 or b0 < 0:  # keep the model physical
            if b0 < 0:
                a0, b0 = max(float(np.mean(v_s)), 0.0), 0.0
            else:
                a0, b0 = 0.0, float(np.sum(v_s * a_s) / np.sum(a_s * a_s))
        noise_sigma = float(np.sqrt(np.mean(v_s)))
        phase_var = (2.0 / steps) * v_s / (modulation[sel].astype(np.float64) ** 2)
        phase_noise = float(np.sqrt(np.mean(phase_var)))
    else:
        a0 = b0 = 0.0
        noise_sigma = phase_noise = float("nan")
    sigma_model = np.sqrt(np.maximum(np.float32(a0) + np.float32(b0) * mean, np.float32(1e-12)))
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = modulation / sigma_model
    return (float(a0), float(b0)), noise_sigma, phase_noise, snr


#: Standard deviations of the fringe-order prediction's error left to pi for the order to be kept
#: (3: one wrong order in about 370 pixels of those so judged).
ORDER_MARGIN = 3.0
#: How much larger than the capture's median a pixel's order spread must be to be judged by it.
ORDER_NOISIER = 4.0


def decode_phase(images, sequence: PhaseShiftSequence, *, full_scale: float | None = None,
                 shadow_modulation: float | None = None, min_modulation: float | None = None,
                 unwrap_tolerance: float = 0.5, compensate: bool = True,
                 saturated: np.ndarray | None = None, full_maps: bool = False) -> PhaseMaps:
    """Decode a captured phase-shifting sequence.

    Parameters
    ----------
    images : (n, h, w) array or sequence of (h, w) arrays
        The capture, in the order of ``sequence`` (see :mod:`rig.patterns`); ``n = sequence.count``.
    sequence : PhaseShiftSequence
    full_scale : float, optional
        Saturation level in image units; by default the maximum of the integer type (255, 65535);
        none for float images. Pass 4095 for 12-bit images stored as uint16.
    shadow_modulation : float, optional
        Pixels whose coarsest-level modulation is below this get no projector light (shadow).
        Default: 1% of ``full_scale`` (of 255 for float images).
    min_modulation : float, optional
        Pixels whose smallest modulation over the levels is below this are masked as low
        modulation. Default: 2.5% of ``full_scale``.
    unwrap_tolerance : float
        Largest accepted disagreement between levels, as a fraction of pi.
    compensate : bool
        Measure and subtract the residual non-linearity error (see the module docstring).
    saturated : (h, w) bool, optional
        Pixels already known to be saturated (from exposure fusion).
    full_maps : bool
        Also return the wrapped phase and the modulation of every level (``wrapped``,
        ``level_modulation``); otherwise those dicts are empty.

    Returns
    -------
    PhaseMaps
    """
    if sequence is None:
        raise InputError("no pattern sequence given to decode the images with")
    stack = as_image_stack(images, sequence.count)
    n_img, h, w = stack.shape
    if full_scale is None:
        full_scale = full_scale_of(stack.dtype)
    scale_ref = full_scale if full_scale is not None else 255.0
    if shadow_modulation is None:
        shadow_modulation = 0.01 * scale_ref
    if min_modulation is None:
        min_modulation = 0.025 * scale_ref
    N = sequence.steps
    shifts = sequence.shifts
    tol = float(unwrap_tolerance) * np.pi
    if saturated is not None and np.shape(saturated) != (h, w):
        raise InputError(f"saturation mask is {np.shape(saturated)}, the images are {(h, w)}")

    # Pixels the projector does not reach are dropped first (from the coarsest level of the first
    # axis, which blur cannot attenuate); everything else works on the compacted list of lit pixels.
    first_axis = sequence.axes[0]
    idx0 = [sequence.index(first_axis, 0, k) for k in range(N)]
    A0 = None
    if N == 4 and stack.dtype == np.uint8:
        # A loose superset of the lit pixels in saturating uint8 arithmetic (SIMD in OpenCV):
        # B >= b_min implies max(|S|, |C|) >= 2 b_min / sqrt(2). The exact test follows on the
        # compacted pixels.
        import cv2

        i0, i1, i2, i3 = (stack[i] for i in idx0)
        m = cv2.max(cv2.absdiff(i1, i3), cv2.absdiff(i0, i2))
        lit_full = m >= np.sqrt(2.0) * shadow_modulation - 1e-9
    else:
        S0, C0, A0, _, _ = _level_sums(stack, idx0, shifts)
        lit_full = (np.hypot(S0, C0) * np.float32(2.0 / N)) >= shadow_modulation
    keep = np.flatnonzero(lit_full.ravel())
    sub = stack.reshape(n_img, -1)[:, keep]
    n_kept = keep.size
    core = _decode_compact(sub, sequence, full_scale, shadow_modulation, min_modulation, tol, compensate)
    if saturated is not None:
        core["sat"] |= np.asarray(saturated, bool).ravel()[keep]

    shadow_c, lowmod_c, sat_c = core["shadow"], core["lowmod"], core["sat"]
    oor_c, fail_c = core["out_of_range"], core["unwrap_fail"]
    lowmod_c &= ~shadow_c
    valid_c = ~(shadow_c | lowmod_c | sat_c | oor_c)
    fail_c &= valid_c
    valid_c &= ~fail_c

    mean_c, Bf_c, var_c = core["mean"], core["level_mod"][first_axis][-1], core["var"]
    (a0, b0), noise_sigma, phase_noise, snr = fit_noise(mean_c, var_c, Bf_c, valid_c, N)
    sigma_c = np.sqrt(np.maximum(np.float32(a0) + np.float32(b0) * mean_c, np.float32(1e-12)))
    # A fringe order is picked from the coarser level's absolute phase scaled by the period ratio:
    # it is wrong once that prediction errs by pi. Its spread per pixel goes as
    # ratio^2 / B_coarse^2 + 1 / B_fine^2 times the noise (v = (2 / N) sigma^2 / B^2), scaled to
    # what the levels' disagreement shows over the valid pixels (its median against a normal's:
    # the noise model also holds systematic residuals, clipping or gamma, that do not move the
    # orders). Where that spread leaves less than ORDER_MARGIN standard deviations to pi (low
    # modulation: dark albedo, strong defocus), the order cannot be trusted and the pixel is an
    # unwrap failure rather than a valid coordinate.
    k2 = np.float32(2.0 / N) * sigma_c * sigma_c
    limit = np.float32((np.pi / ORDER_MARGIN) ** 2)
    untrusted = np.zeros(n_kept, bool)
    for axis in sequence.axes:
        periods, mods = sequence.periods(axis), core["level_mod"][axis]
        for level in range(1, len(periods)):
            ratio = np.float32(periods[level - 1] / periods[level])
            with np.errstate(divide="ignore", invalid="ignore"):
                spread2 = k2 * (ratio * ratio / (mods[level - 1] * mods[level - 1]) + 1 / (mods[level] * mods[level]))
                seen = core["resid"][axis][level - 1]
                use = valid_c & np.isfinite(spread2) & (spread2 > 0)
                if np.count_nonzero(use) < 100:
                    continue
                sample = np.flatnonzero(use)[:: max(1, int(np.count_nonzero(use)) // 50_000)]
                scale = np.median(seen[sample] ** 2 / spread2[sample]) / 0.455  # chi-square(1)'s median
                typical = np.median(spread2[sample])
            # ... and only where the pixel is noisier than most (ORDER_NOISIER): a systematic error
            # (an uncompensated gamma) moves every pixel's levels alike and is bounded, not a tail
            untrusted |= (np.float32(scale) * spread2 > limit) & (spread2 > np.float32(ORDER_NOISIER * typical))
    if np.any(untrusted & valid_c):  # the noise figures are over the valid pixels: those left
        fail_c |= untrusted & valid_c
        valid_c &= ~untrusted
        (a0, b0), noise_sigma, phase_noise, snr = fit_noise(mean_c, var_c, Bf_c, valid_c, N)
        sigma_c = np.sqrt(np.maximum(np.float32(a0) + np.float32(b0) * mean_c, np.float32(1e-12)))
    std_of = {}  # per axis: sqrt(2 / N) sigma / B of its finest level, in projector pixels
    for axis in sequence.axes:
        with np.errstate(divide="ignore", invalid="ignore"):
            std_of[axis] = np.float32(np.sqrt(2.0 / N) * sequence.periods(axis)[-1] / TWO_PI) * sigma_c / \
                core["level_mod"][axis][-1]

    def full(values, fill, dtype):
        out = np.full(h * w, fill, dtype)
        out[keep] = values
        return out.reshape(h, w)

    valid = full(valid_c, False, bool)
    if "columns" in core["coords"]:
        column = full(np.where(valid_c, core["coords"]["columns"], np.nan), np.nan, np.float64)
        coord_std = full(np.where(valid_c, std_of["columns"], np.inf), np.inf, np.float32)
    else:  # rows only: no column anywhere
        column = np.full((h, w), np.nan)
        coord_std = np.full((h, w), np.inf, np.float32)
    row = row_std = None
    if "rows" in core["coords"]:
        row = full(np.where(valid_c, core["coords"]["rows"], np.nan), np.nan, np.float64)
        row_std = full(np.where(valid_c, std_of["rows"], np.inf), np.inf, np.float32)
    mean = np.zeros(h * w, np.float32)
    mean[keep] = mean_c
    if n_kept < h * w:  # texture of the unlit pixels: the mean of the coarsest column level is enough
        rest = np.flatnonzero(~lit_full.ravel())
        if A0 is None:
            flat = stack.reshape(n_img, -1)
            acc = flat[idx0[0], rest].astype(np.float32)
            for i in idx0[1:]:
                acc += flat[i, rest]
            mean[rest] = acc * np.float32(1.0 / N)
        else:
            mean[rest] = A0.ravel()[rest]
    mean = mean.reshape(h, w)
    if full_maps:
        wrapped = {a: np.stack([full(x, np.nan, np.float32) for x in v]) for a, v in core["wrapped"].items()}
        level_mod = {a: np.stack([full(x, 0, np.float32) for x in v]) for a, v in core["level_mod"].items()}
    else:
        wrapped, level_mod = {}, {}
    modulation = full(Bf_c, 0, np.float32)
    masks = {"shadow": full(shadow_c, True, bool), "low_modulation": full(lowmod_c, False, bool),
             "saturated": full(sat_c & ~shadow_c, False, bool), "unwrap_failure": full(fail_c, False, bool),
             "out_of_range": full(oor_c & ~shadow_c, False, bool)}
    n_pix = h * w
    n_valid = int(valid_c.sum())
    n_fail = int(fail_c.sum())
    stats = {
        "pixels": n_pix,
        "valid_pixels": n_valid,
        "valid_fraction": n_valid / n_pix,
        "unwrap_failures": n_fail,
        "unwrap_failure_fraction": n_fail / max(n_valid + n_fail, 1),
        "saturated_pixels": int((sat_c & ~shadow_c).sum()),
        "shadow_pixels": int(n_pix - n_kept + shadow_c.sum()),
        "low_modulation_pixels": int(lowmod_c.sum()),
        "noise_sigma": noise_sigma,
        "phase_noise_rad": phase_noise,
        "compensation_rad": core["compensation"],
        "sequence": sequence.describe(),
        "axes": list(sequence.axes),
    }
    for axis in sequence.axes:
        stats["column_quantum" if axis == "columns" else "row_quantum"] = 0.0
    return PhaseMaps(column=column, row=row, valid=valid, mean=mean, modulation=modulation,
                     quality=full(np.where(valid_c, snr, 0), 0, np.float32),
                     coord_std=coord_std,
                     masks=masks, wrapped=wrapped, level_modulation=level_mod,
                     noise_sigma=noise_sigma, phase_noise=phase_noise, noise_model=(float(a0), float(b0)),
                     stats=stats, row_std=row_std)


def _decode_compact(sub, sequence, full_scale, shadow_modulation, min_modulation, tol, compensate):
    """The decoder on a compacted capture ``sub`` (n_images, m): 1-D maps over the m pixels."""
    N = sequence.steps
    shifts = sequence.shifts
    m = sub.shape[1]
    sat = np.zeros(m, bool)
    mean_acc = np.zeros(m, np.float32)
    rss_acc = np.zeros(m, np.float32) if N > 3 else None
    coords, wrapped, level_mod = {}, {}, {}
    shadow = np.zeros(m, bool)
    lowmod = np.zeros(m, bool)
    unwrap_fail = np.zeros(m, bool)
    out_of_range = np.zeros(m, bool)
    consistency = []
    resids = {}  # per axis, per level after the first: the coarser level's prediction minus the finer
    compensation = {}
    n_levels_total = 0
    for axis in sequence.axes:
        periods = sequence.periods(axis)
        length = sequence.projector_size[0] if axis == "columns" else sequence.projector_size[1]
        phis, mods = [], []
        Phi = None
        axis_fail = np.zeros(m, bool)
        for level, period in enumerate(periods):
            idx = [sequence.index(axis, level, k) for k in range(N)]
            S, C, A, rss, vmax = _level_sums(sub, idx, shifts)
            n_levels_total += 1
            mean_acc += A
            if rss is not None:
                rss_acc += rss
            if full_scale is not None:
                sat |= vmax >= full_scale
            phi = np.arctan2(S, C)  # (-pi, pi]
            B = np.hypot(S, C) * np.float32(2.0 / N)
            mods.append(B)
            if level == 0:
                # The coarsest level is unique over the projector; its phase runs over
                # [0, 2 pi length / P]: centre the unused gap on the wrap-around.
                gap = TWO_PI * (1 - length / period)
                Phi = np.mod(phi + np.float32(gap / 2), np.float32(TWO_PI)) - np.float32(gap / 2)
                shadow |= B < shadow_modulation
                phis.append(phi)
                continue
            ratio = periods[level - 1] / period
            predicted = Phi * np.float32(ratio)
            order = np.round((predicted - phi) / np.float32(TWO_PI))
            Phi_new = phi + np.float32(TWO_PI) * order
            resid = predicted - Phi_new
            if compensate:
                fit_px = (np.abs(resid) <= tol) & ~shadow & (B >= min_modulation)
                sel = np.flatnonzero(fit_px)
                if sel.size > 200:
                    # resid = ratio * err_coarse - err_fine: fit -err_fine as a function of phi
                    if sel.size > 50_000:
                        sel = sel[:: sel.size // 50_000 + 1]
                    coef = _fit_periodic_error(phi[sel], -resid[sel], N)
                    corr = _eval_periodic(phi, coef, N)
                    Phi_new = Phi_new - corr
                    phi = phi - corr
                    resid = predicted - Phi_new
                    compensation[f"{axis}[{level}]"] = float(np.hypot(coef[0], coef[1]))
            if axis == sequence.axes[0] and level == len(periods) - 1:
                consistency.append((resid, mods[level - 1], B, ratio))
            axis_fail |= np.abs(resid) > tol
            resids.setdefault(axis, []).append(resid)
            Phi = Phi_new
            phis.append(phi)
        lowmod |= np.min(np.stack(mods), axis=0) < min_modulation
        coord = coords_of(Phi.astype(np.float64), periods[-1])
        out_of_range |= (coord < -0.5) | (coord > length - 0.5)
        unwrap_fail |= axis_fail
        coords[axis] = coord
        wrapped[axis] = phis
        level_mod[axis] = mods
    if rss_acc is not None:
        var = rss_acc / np.float32(n_levels_total * (N - 3))
    else:
        # N = 3 has no residual: use the disagreement of the two finest levels of the first axis,
        # var(resid) = ratio^2 v_coarse + v_fine with v = (2 / N) sigma^2 / B^2.
        resid, B_c, B_f, ratio = consistency[0] if consistency else (np.zeros(m, np.float32),) * 3 + (1.0,)
        with np.errstate(divide="ignore", invalid="ignore"):
            var = resid * resid / (np.float32(2.0 / N) * (np.float32(ratio * ratio) / (B_c * B_c) + 1 / (B_f * B_f)))
    return {"sat": sat, "mean": mean_acc / np.float32(n_levels_total), "var": var, "coords": coords,
            "wrapped": wrapped, "level_mod": level_mod, "shadow": shadow, "lowmod": lowmod,
            "unwrap_fail": unwrap_fail, "out_of_range": out_of_range, "compensation": compensation,
            "resid": resids}
