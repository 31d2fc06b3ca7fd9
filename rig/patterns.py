"""Multi-frequency N-step sinusoidal phase-shifting patterns.

One sequence holds, for each of its axes (columns, then rows; either may be left out, so that the
fringes run one way, the other way or both ways), each frequency level from coarse to fine, ``N``
phase-shifted sinusoids:

    L_k(u) = 1/2 + 1/2 cos(Phi(u) - delta_k),   Phi(u) = 2 pi (u + 1/2) / P,   delta_k = 2 pi k / N

with ``u`` the projector column (or row: the fringes then run along the projector's rows;
pixel centres at integers, see :mod:`rig.camera_model`), ``P`` the
period of the level in projector pixels and ``L`` the *linear* light wanted. The 8-bit value sent to
the projector is ``round(255 * L^(1 / gamma))``, pre-correcting a projector whose light goes as
``(value / 255)^gamma``. The coarsest period is at least the projector's width (height), so its phase
is unique over the whole projector; each finer period is about 8 times shorter, the ratio at which
temporal unwrapping stays essentially error-free.

Image ``index(axis, level, step)`` is ``(axis * n_levels + level) * N + step``, with the axes that
the sequence has in the order columns, rows: a rows-only sequence starts with its rows.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.errors import InputError

#: Periods in projector pixels, coarse to fine, for a 1280-pixel-wide projector: ratios 8.5 and 8.
DEFAULT_COLUMN_PERIODS = (1360.0, 160.0, 20.0)
DEFAULT_ROW_PERIODS = (1024.0, 128.0, 16.0)


def default_periods(length: int, finest: float = 20.0, ratio: float = 8.0) -> tuple:
    """Periods (coarse to fine) from ``finest`` up by ``ratio`` until one covers ``length`` pixels
    (with a 5% margin, so the coarse phase never wraps at the projector's edge)."""
    periods = [float(finest)]
    while periods[-1] < 1.05 * length:
        nxt = periods[-1] * ratio
        if nxt >= 0.9 * length:  # the last level: stretch it to cover the projector with a margin
            nxt = max(nxt, 1.0625 * length)
        periods.append(nxt)
    return tuple(reversed(periods))


@dataclass(frozen=True)
class PhaseShiftSequence:
    """The layout of a phase-shifting capture.

    Parameters
    ----------
    projector_size : (int, int)
        ``(width, height)`` of the projector.
    steps : int
        Phase steps per level, ``N >= 3``.
    column_periods : tuple of float
        Periods (projector pixels), coarse to fine, of the column patterns (vertical stripes). The
        first must be at least the projector width. ``()`` captures rows only (for a rig whose
        projector sits above or below the camera, where rows carry the depth).
    row_periods : tuple of float, optional
        The same for rows (horizontal stripes); ``()`` captures columns only. At least one of the
        two is needed.
    gamma : float
        Projector gamma the patterns are pre-corrected for (1 = none).
    """

    projector_size: tuple = (1280, 800)
    steps: int = 4
    column_periods: tuple = DEFAULT_COLUMN_PERIODS
    row_periods: tuple = ()
    gamma: float = 1.0

    def __post_init__(self):
        w, h = (int(v) for v in self.projector_size)
        object.__setattr__(self, "projector_size", (w, h))
        object.__setattr__(self, "column_periods", tuple(float(p) for p in self.column_periods))
        object.__setattr__(self, "row_periods", tuple(float(p) for p in self.row_periods))
        if int(self.steps) != self.steps or self.steps < 3:
            raise InputError(f"phase shifting needs at least 3 steps, got {self.steps}")
        if not self.column_periods and not self.row_periods:
            raise InputError("the sequence needs column or row periods (or both)",
                             hint="give column_periods for vertical fringes, row_periods for horizontal ones")
        for name, periods, length in (("column", self.column_periods, w), ("row", self.row_periods, h)):
            if not periods:
                continue
            if periods[0] < length:
                raise InputError(f"the coarsest {name} period {periods[0]:g} px is shorter than the projector "
                                 f"({length} px): the phase would not be unique", hint="add a coarser level")
            if any(b >= a for a, b in zip(periods, periods[1:])) or periods[-1] < 2:
                raise InputError(f"{name} periods must decrease from coarse to fine and stay >= 2 px: {periods}")
        if not self.gamma > 0:
            raise InputError(f"projector gamma must be positive, got {self.gamma}")

    @property
    def axes(self) -> tuple:
        """The axes the sequence encodes, in image order: ``"columns"`` and/or ``"rows"``."""
        return (("columns",) if self.column_periods else ()) + (("rows",) if self.row_periods else ())

    def periods(self, axis: str) -> tuple:
        return self.column_periods if axis == "columns" else self.row_periods

    @property
    def count(self) -> int:
        """Number of images in the sequence."""
        return self.steps * (len(self.column_periods) + len(self.row_periods))

    def index(self, axis: str, level: int, step: int) -> int:
        base = 0 if axis == "columns" else self.steps * len(self.column_periods)
        return base + level * self.steps + step

    @property
    def shifts(self) -> np.ndarray:
        """Phase shifts ``delta_k = 2 pi k / N``, ``(N,)``."""
        return 2 * np.pi * np.arange(self.steps) / self.steps

    def describe(self) -> str:
        parts = [f"{len(self.periods(a))} levels x {self.steps} steps ({a})" for a in self.axes]
        return " + ".join(parts)

    def to_json(self) -> dict:
        return {"projector_size": list(self.projector_size), "steps": self.steps,
                "column_periods": list(self.column_periods), "row_periods": list(self.row_periods),
                "gamma": self.gamma}

    @classmethod
    def from_json(cls, data: dict) -> "PhaseShiftSequence":
        return cls(tuple(data["projector_size"]), int(data["steps"]), tuple(data["column_periods"]),
                   tuple(data.get("row_periods", ())), float(data.get("gamma", 1.0)))


def phase_of(coords: np.ndarray, period: float) -> np.ndarray:
    """Absolute phase ``2 pi (u + 1/2) / P`` of projector coordinates ``u`` (any shape)."""
    return 2 * np.pi * (np.asarray(coords, dtype=float) + 0.5) / period


def coords_of(phase: np.ndarray, period: float) -> np.ndarray:
    """Inverse of :func:`phase_of`."""
    return np.asarray(phase) * (period / (2 * np.pi)) - 0.5


def phase_patterns(sequence: PhaseShiftSequence) -> np.ndarray:
    """Render the sequence for the projector.

    Returns
    -------
    patterns : (sequence.count, height, width) uint8
    """
    w, h = sequence.projector_size
    out = np.empty((sequence.count, h, w), dtype=np.uint8)
    inv_gamma = 1.0 / sequence.gamma
    for axis in sequence.axes:
        length = w if axis == "columns" else h
        coords = np.arange(length, dtype=float)
        for level, period in enumerate(sequence.periods(axis)):
            phi = phase_of(coords, period)
            for step, delta in enumerate(sequence.shifts):
                linear = 0.5 + 0.5 * np.cos(phi - delta)
                line = np.round(255.0 * np.clip(linear, 0, 1) ** inv_gamma).astype(np.uint8)
                out[sequence.index(axis, level, step)] = line[None, :] if axis == "columns" else line[:, None]
    return out


# -- measuring the projector's gamma ----------------------------------------------------------------

#: Grey levels shown to measure the projector's gamma: black, white, and levels in between.
GAMMA_LEVELS = (0, 255, 40, 64, 96, 128, 160, 192, 224)


def gamma_patterns(projector_size, levels=GAMMA_LEVELS) -> np.ndarray:
    """Uniform frames at ``levels`` (the first two must be 0 and 255): ``(k, height, width)`` uint8."""
    levels = [int(v) for v in levels]
    if levels[:2] != [0, 255] or len(levels) < 4 or not all(0 <= v <= 255 for v in levels):
        raise InputError(f"gamma levels must start with 0 and 255 and hold at least two more levels, got {levels}")
    w, h = (int(v) for v in projector_size)
    return np.stack([np.full((h, w), v, np.uint8) for v in levels])


def fit_gamma(images, levels=GAMMA_LEVELS, *, full_scale: float | None = None,
              min_contrast: float | None = None) -> float:
    """Projector gamma from captures of :func:`gamma_patterns`.

    Per pixel, ``(I(v) - I(0)) / (I(255) - I(0)) = (v / 255)^gamma`` whatever the albedo and the
    ambient light; the median over the well-lit, unsaturated pixels per level is fitted in log-log.

    Parameters
    ----------
    images : (k, h, w) array
        Captures of the frames of :func:`gamma_patterns`, in order.
    levels : sequence of int
    full_scale : float, optional
        Saturation level (default: the integer type's maximum).
    min_contrast : float, optional
        Smallest white-minus-black difference of a pixel used (default 20% of full scale).

    Returns
    -------
    gamma : float
    """
    stack = np.asarray(images, dtype=np.float64)
    levels = np.asarray(levels, dtype=float)
    if stack.ndim != 3 or len(stack) != len(levels):
        raise InputError(f"gamma measurement needs {len(levels)} grey images, got an array of shape {stack.shape}")
    if full_scale is None:
        dtype = np.asarray(images).dtype
        full_scale = float(np.iinfo(dtype).max) if np.issubdtype(dtype, np.integer) else np.inf
    if min_contrast is None:
        min_contrast = 0.2 * (full_scale if np.isfinite(full_scale) else stack.max())
    black, white = stack[0], stack[1]
    use = (white - black >= min_contrast) & (stack.max(axis=0) < full_scale)
    if use.sum() < 50:
        raise InputError("too few well-lit pixels to measure the projector's gamma",
                         hint="point the projector at a matte light surface filling the camera's view")
    norm = (stack[2:, use] - black[use]) / (white[use] - black[use])
    med = np.median(norm, axis=1)
    x = np.log(levels[2:] / 255.0)
    ok = (med > 0.01) & (med < 0.99)
    if ok.sum() < 2:
        raise InputError("the grey levels do not resolve the projector's response")
    y = np.log(med[ok])
    return float(np.sum(x[ok] * y) / np.sum(x[ok] * x[ok]))  # least squares through the origin
