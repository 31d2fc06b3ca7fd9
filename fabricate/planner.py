"""Motion time from a model of GRBL 1.1's planner (planner.c), vectorised over a whole program.

What GRBL does, and what is modelled:

- Each line of motion is a block with its length, unit vector, nominal speed (the feed, or the rapid
  rate for G0, limited so that no axis exceeds its ``$11x`` max rate) and acceleration (``$12x``,
  limited the same way: ``limit_value_by_axis_maximum``).
- Junction speed between two blocks by *junction deviation* (``$11``): with ``cos(theta)`` the
  cosine of the angle between the incoming and outgoing directions' reversal,
  ``v^2 = a_j * delta * sin(theta/2) / (1 - sin(theta/2))``, where ``a_j`` is the acceleration limit
  along the difference of the two unit vectors. Straight on is unlimited, a reversal stops. The
  entry speed is capped by both blocks' nominal speeds.
- Look-ahead: the planner keeps ``blocks`` blocks (15 usable of GRBL's 16) and plans the newest one
  to end at rest, so a block can be entered only as fast as the machine could still stop within the
  blocks already received. While a block executes, the window slides on: its exit speed is planned
  with the next ``blocks - 1`` blocks known. (The reverse pass over that window is a sliding minimum
  over prefix sums here, not a loop.)
- Forward pass: no block may speed up faster than its acceleration allows from the previous exit.
- Synchronisation: a spindle/laser state change (``M3``/``M4``/``M5``) makes GRBL empty the buffer
  (``spindle_sync`` -> ``protocol_buffer_synchronize``, even in laser mode): motion comes to rest
  there. So does a dwell or the start of the program.
- Each block then runs a trapezoid (or triangle) profile; the times add up.

Not modelled: the stepper's segment timing (AMASS), serial streaming stalls and override changes;
for laser jobs whose segments are longer than a fraction of a millimetre these stay small.

The model is reusable: :func:`plan_blocks` takes plain arrays, so a GRBL emulator can ask for the
time (and the speed profile) of the blocks it receives.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view


@dataclass(frozen=True)
class Machine:
    """GRBL settings that shape motion time (and the bed the G-code must stay on).

    Attributes
    ----------
    max_rate : (2,) float
        ``$110``, ``$111``: axis max rates, mm/min.
    acceleration : (2,) float
        ``$120``, ``$121``: axis accelerations, mm/s^2.
    junction_deviation : float
        ``$11``, mm.
    blocks : int
        Usable planner blocks (GRBL 1.1 on an Uno: 15 of 16; grblHAL: 100 or more).
    bed : (2,) float
        Travel of X and Y (``$130``, ``$131``), mm.
    """

    max_rate: tuple = (6000.0, 6000.0)
    acceleration: tuple = (1000.0, 1000.0)
    junction_deviation: float = 0.01
    blocks: int = 15
    bed: tuple = (600.0, 400.0)


_BIG = 1e30


def _axis_limit(limits: np.ndarray, unit: np.ndarray) -> np.ndarray:
    """GRBL's ``limit_value_by_axis_maximum``: largest value along ``unit`` within every axis' limit."""
    with np.errstate(divide="ignore"):
        r = np.where(np.abs(unit) > 1e-12, limits[None, :] / np.abs(unit), np.inf)
    return r.min(axis=1)


@dataclass(frozen=True)
class Plan:
    """Per-block result of :func:`plan_blocks` (speeds mm/s, times s)."""

    length: np.ndarray
    nominal: np.ndarray
    entry: np.ndarray
    exit: np.ndarray
    time: np.ndarray

    @property
    def total_s(self) -> float:
        return float(self.time.sum())


def plan_blocks(points, feed_mm_min, *, rapid=None, sync_before=None, machine: Machine = Machine(),
                start=(0.0, 0.0)) -> Plan:
    """Plan a sequence of straight moves the way GRBL does and time them.

    Parameters
    ----------
    points : (n, 2) float
        Target of each move, mm (absolute).
    feed_mm_min : (n,) float
        Programmed feed of each move (ignored for rapids), mm/min.
    rapid : (n,) bool, optional
        Which moves are G0 (run at the axis max rates).
    sync_before : (n,) bool, optional
        Moves that follow a buffer synchronisation (M3/M4/M5, dwell): they start from rest.
    machine : Machine
    start : (2,) float
        Where the tool is before the first move.

    Returns
    -------
    Plan
    """
    P = np.asarray(points, float).reshape(-1, 2)
    n = len(P)
    feed = np.broadcast_to(np.asarray(feed_mm_min, float), (n,)).astype(float)
    rapid = np.zeros(n, bool) if rapid is None else np.asarray(rapid, bool)
    sync = np.zeros(n, bool) if sync_before is None else np.asarray(sync_before, bool)
    prev = np.vstack([np.asarray(start, float)[None], P[:-1]]) if n else np.zeros((0, 2))
    d = P - prev
    L = np.hypot(d[:, 0], d[:, 1])
    keep = L > 1e-6                         # GRBL drops zero-length blocks
    if not keep.all():
        # a sync before a dropped block still applies to the next block that moves
        sync = sync.copy()
        carry = False
        for i in range(n):
            carry = carry or sync[i]
            if keep[i]:
                sync[i] = carry
                carry = False
        P, feed, rapid, sync, d, L = P[keep], feed[keep], rapid[keep], sync[keep], d[keep], L[keep]
        n = len(P)
    if n == 0:
        z = np.zeros(0)
        return Plan(z, z, z, z, z)
    u = d / L[:, None]
    amax = np.asarray(machine.acceleration, float)
    vmax = np.asarray(machine.max_rate, float) / 60.0
    a = _axis_limit(amax, u)
    rate_limit = _axis_limit(vmax, u)
    nominal = np.where(rapid, rate_limit, np.minimum(feed / 60.0, rate_limit))

    # junction speeds (squared) at the entry of each block
    vj2 = np.zeros(n)
    if n > 1:
        cos_t = -np.sum(u[1:] * u[:-1], axis=1)          # GRBL's junction_cos_theta
        ju = u[1:] - u[:-1]
        jn = np.linalg.norm(ju, axis=1)
        ju = np.where(jn[:, None] > 1e-12, ju / np.maximum(jn, 1e-12)[:, None], 0.0)
        aj = _axis_limit(amax, ju)
        sin_half = np.sqrt(np.clip(0.5 * (1.0 - cos_t), 0.0, 1.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            v2 = aj * machine.junction_deviation * sin_half / (1.0 - sin_half)
        v2 = np.where(cos_t > 0.999999, 0.0, v2)           # reversal: stop
        v2 = np.where(cos_t < -0.999999, _BIG, v2)         # straight on: no junction limit
        vj2[1:] = v2
    nom2 = nominal ** 2
    max_entry = np.minimum(vj2, nom2)
    max_entry[1:] = np.minimum(max_entry[1:], nom2[:-1])
    max_entry[0] = 0.0
    max_entry[sync] = 0.0

    # Reverse pass over the look-ahead window. With S[k] = sum_{i<k} 2 a_i L_i, the largest entry
    # (squared) of block j from which the machine can still stop within blocks j .. j+B-1 is
    # min_{j <= m < j+B} (max_entry[m] + S[m]) - S[j], and also S[j+B] - S[j] (rest at the end).
    # The entry of block j is planned while block j-1 runs, knowing blocks j .. j+B-2.
    B = max(1, int(machine.blocks) - 1)
    twoad = 2.0 * a * L
    S = np.concatenate([[0.0], np.cumsum(twoad)])
    val = max_entry + S[:-1]
    # minimum over the window of B blocks starting at each j
    win = sliding_window_view(np.concatenate([val, np.full(B - 1, np.inf)]), B).min(axis=1)
    end = S[np.minimum(np.arange(n) + B, n)]
    end = np.where(np.arange(n) + B >= n, np.inf, end)   # the program's end is handled below
    reverse = np.minimum(win, end) - S[:-1]
    # the last block of the program ends at rest: entries within reach of the end are capped too
    reverse = np.minimum(reverse, S[-1] - S[:-1])
    reverse = np.clip(reverse, 0.0, None)

    # Forward pass: entry[j] = min(reverse[j], entry[j-1] + 2 a_{j-1} L_{j-1}), entry[0] = 0.
    # As a closed form: entry[j] = min_{k <= j} (reverse[k] + S[j] - S[k]).
    entry2 = np.minimum.accumulate(reverse - S[:-1]) + S[:-1]
    entry2 = np.minimum(entry2, reverse)
    exit2 = np.append(entry2[1:], 0.0)
    # a block cannot leave faster than it can reach from its entry
    exit2 = np.minimum(exit2, entry2 + twoad)

    v0, v1, vn = np.sqrt(entry2), np.sqrt(exit2), nominal
    acc_d = (nom2 - entry2) / (2.0 * a)
    dec_d = (nom2 - exit2) / (2.0 * a)
    trap = acc_d + dec_d <= L
    with np.errstate(invalid="ignore", divide="ignore"):
        t_trap = (vn - v0) / a + (vn - v1) / a + (L - acc_d - dec_d) / vn
        vp2 = np.maximum((2.0 * a * L + entry2 + exit2) / 2.0, np.maximum(entry2, exit2))
        vp = np.sqrt(vp2)
        t_tri = (vp - v0) / a + (vp - v1) / a
    t = np.where(trap, t_trap, t_tri)
    return Plan(length=L, nominal=nominal, entry=v0, exit=v1, time=t)


def trapezoid_time(length: float, speed: float, accel: float, v_entry: float = 0.0,
                   v_exit: float = 0.0) -> float:
    """Time of one move of ``length`` at cruise ``speed`` (mm/s) with ``accel`` (mm/s^2)."""
    da = (speed ** 2 - v_entry ** 2) / (2 * accel)
    dd = (speed ** 2 - v_exit ** 2) / (2 * accel)
    if da + dd <= length:
        return (speed - v_entry) / accel + (speed - v_exit) / accel + (length - da - dd) / speed
    vp = np.sqrt((2 * accel * length + v_entry ** 2 + v_exit ** 2) / 2)
    return float((vp - v_entry) / accel + (vp - v_exit) / accel)
