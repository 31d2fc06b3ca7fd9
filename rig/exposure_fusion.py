"""Fuse captures of one sequence taken at several exposures, per pixel.

For shiny or dark objects no single exposure suits every pixel. Each pixel takes all the images of
its sequence from one exposure: the unsaturated one with the highest modulation (of the finest level
of its first axis), so the N-step fit stays consistent within the pixel. Values are rescaled to the longest
exposure, so the fused capture reads like one long exposure that never saturates.
"""
from __future__ import annotations

import numpy as np

from geometry.errors import InputError

from .patterns import PhaseShiftSequence
from .image_stack import as_image_stack
from .phase_decode import _level_sums, full_scale_of


def fuse_exposures(captures, sequence: PhaseShiftSequence, *, exposures=None, full_scale: float | None = None):
    """Fuse several captures of ``sequence`` taken at different exposures.

    Parameters
    ----------
    captures : list of (n, h, w) arrays
        One full capture per exposure, all the same size and type.
    sequence : PhaseShiftSequence
    exposures : sequence of float, optional
        Exposure of each capture (any unit; only the ratios matter). Default: all equal.
    full_scale : float, optional
        Saturation level; by default the maximum of the integer type.

    Returns
    -------
    fused : (n, h, w) float32
        The fused capture, in units of the longest exposure. Decode it with ``full_scale=None``
        and ``saturated=saturated``.
    choice : (h, w) int
        Index of the exposure each pixel took.
    saturated : (h, w) bool
        Pixels saturated even in the exposure they took (all exposures saturated).
    """
    captures = [as_image_stack(c, sequence.count, what=f"exposure {i} of the sequence")
                for i, c in enumerate(captures)] if captures is not None else []
    if not captures:
        raise InputError("no captures to fuse")
    shapes = {c.shape for c in captures}
    if len(shapes) != 1:
        raise InputError(f"the exposures differ in size: {sorted(shapes)}")
    exposures = np.ones(len(captures)) if exposures is None else np.asarray(exposures, float)
    if exposures.shape != (len(captures),) or not np.all(exposures > 0):
        raise InputError(f"need one positive exposure per capture ({len(captures)}), got {exposures.tolist()}")
    if full_scale is None:
        full_scale = full_scale_of(captures[0].dtype)
    N = sequence.steps
    axis = sequence.axes[0]  # the finest level of the first axis (columns, or rows for rows only)
    fine = [sequence.index(axis, len(sequence.periods(axis)) - 1, k) for k in range(N)]
    scores, sats = [], []
    for c in captures:
        S, C, *_ = _level_sums(c, fine, sequence.shifts)
        B = np.hypot(S, C) * np.float32(2.0 / N)
        if full_scale is not None:
            sat = (c >= full_scale).any(axis=0)
        else:
            sat = np.zeros(B.shape, bool)
        scores.append(np.where(sat, -1.0, B))
        sats.append(sat)
    scores = np.stack(scores)
    sats = np.stack(sats)
    choice = np.argmax(scores, axis=0)
    all_sat = sats.all(axis=0)
    choice[all_sat] = int(np.argmin(exposures))  # the least saturated guess
    ref = float(exposures.max())
    fused = np.empty(captures[0].shape, np.float32)
    for i, c in enumerate(captures):
        sel = choice == i
        if sel.any():
            fused[:, sel] = c[:, sel].astype(np.float32) * np.float32(ref / exposures[i])
    return fused, choice, all_sat
