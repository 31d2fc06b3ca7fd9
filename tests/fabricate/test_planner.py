"""The GRBL planner model: analytic profiles, junction deviation, look-ahead, synchronisation.

Truths: closed-form trapezoid and triangle times, GRBL's junction formula evaluated by hand for a
right angle, the stopping-distance bound of a 15-block look-ahead, and a plain block-by-block
re-implementation of planner.c's reverse and forward passes (loops, no prefix sums).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fabricate.planner import Machine, plan_blocks

M = Machine(max_rate=(6000.0, 6000.0), acceleration=(1000.0, 1000.0), junction_deviation=0.01,
            blocks=15, bed=(600.0, 400.0))


def test_single_move_trapezoid_and_triangle():
    # 100 mm at 50 mm/s, a = 1000: 2 x 0.05 s ramps over 1.25 mm each, 97.5 mm cruise
    p = plan_blocks([[100.0, 0.0]], [3000.0], machine=M)
    assert p.total_s == pytest.approx(2 * 0.05 + 97.5 / 50.0, rel=1e-12)
    # 1 mm never reaches 50 mm/s: triangle, t = 2 sqrt(L / a)
    p = plan_blocks([[1.0, 0.0]], [3000.0], machine=M)
    assert p.total_s == pytest.approx(2 * math.sqrt(1.0 / 1000.0), rel=1e-12)


def test_collinear_segments_run_as_one_move():
    x = np.linspace(10.0, 100.0, 10)
    p = plan_blocks(np.column_stack([x, np.zeros(10)]), 3000.0, machine=M)
    assert p.total_s == pytest.approx(2 * 0.05 + 97.5 / 50.0, rel=1e-9)


def test_right_angle_junction_speed_by_junction_deviation():
    sq = [[100.0, 0.0], [100.0, 100.0]]
    p = plan_blocks(sq, 3000.0, machine=M)
    # GRBL: cos = -u1.u2 = 0, sin(theta/2) = sqrt(0.5); the junction direction (-1, 1)/sqrt2 lets
    # each axis give 1000 mm/s^2, so a_j = 1000 sqrt2
    s = math.sqrt(0.5)
    v = math.sqrt(1000.0 * math.sqrt(2.0) * 0.01 * s / (1.0 - s))
    assert p.entry[1] == pytest.approx(v, rel=1e-9)
    t_leg = (50.0 - 0.0) / 1000.0 + (50.0 - v) / 1000.0 + (100.0 - 1.25 - (2500 - v * v) / 2000.0) / 50.0
    assert p.total_s == pytest.approx(2 * t_leg, rel=1e-9)


def test_reversal_stops_and_sync_stops():
    p = plan_blocks([[50.0, 0.0], [0.0, 0.0]], 3000.0, machine=M)
    assert p.entry[1] == 0.0
    one = plan_blocks([[50.0, 0.0]], 3000.0, machine=M).total_s
    assert p.total_s == pytest.approx(2 * one, rel=1e-12)
    # an M5/M4 between two collinear moves makes GRBL drain the buffer: rest in between
    p = plan_blocks([[50.0, 0.0], [100.0, 0.0]], 3000.0, sync_before=[False, True], machine=M)
    assert p.entry[1] == 0.0
    assert p.total_s == pytest.approx(2 * one, rel=1e-12)


def test_rapid_diagonal_uses_both_axes_limits():
    # G0 along the diagonal: each axis may run 100 mm/s and 1000 mm/s^2, so 141.4 mm/s, 1414 mm/s^2
    p = plan_blocks([[300.0, 300.0]], [0.0], rapid=[True], machine=M)
    L, v, a = 300.0 * math.sqrt(2), 100.0 * math.sqrt(2), 1000.0 * math.sqrt(2)
    assert p.total_s == pytest.approx(2 * v / a + (L - v * v / a) / v, rel=1e-12)


def test_look_ahead_limits_speed_over_tiny_segments():
    # 0.1 mm segments at 6000 mm/min: the machine must be able to stop within the 14 blocks it
    # knows ahead, so v^2 <= 2 a (14 x 0.1 mm) however long the straight line
    n = 2000
    x = 0.1 * np.arange(1, n + 1)
    p = plan_blocks(np.column_stack([x, np.zeros(n)]), 6000.0, machine=M)
    vmax = math.sqrt(2 * 1000.0 * 14 * 0.1)
    assert p.entry[n // 2] == pytest.approx(vmax, rel=1e-9)
    assert p.entry.max() <= vmax + 1e-9
    # and with grblHAL's 100 blocks it reaches the 100 mm/s feed
    big = plan_blocks(np.column_stack([x, np.zeros(n)]), 6000.0,
                      machine=Machine(blocks=100))
    assert big.entry[n // 2] == pytest.approx(100.0, rel=1e-9)
    assert big.total_s < p.total_s


def _reference(points, feed, machine, rapid=None, sync=None):
    """planner.c, block by block: reverse pass over the window, then forward pass, then profiles."""
    P = np.asarray(points, float)
    n = len(P)
    rapid = np.zeros(n, bool) if rapid is None else rapid
    sync = np.zeros(n, bool) if sync is None else sync
    amax = np.array(machine.acceleration)
    vmax = np.array(machine.max_rate) / 60.0
    prev = np.vstack([[0.0, 0.0], P[:-1]])
    blocks = []
    for i in range(n):
        d = P[i] - prev[i]
        L = math.hypot(*d)
        u = d / L
        a = min(amax[k] / abs(u[k]) for k in range(2) if abs(u[k]) > 1e-12)
        rate = min(vmax[k] / abs(u[k]) for k in range(2) if abs(u[k]) > 1e-12)
        nominal = rate if rapid[i] else min(feed[i] / 60.0, rate)
        if i == 0 or sync[i]:
            vj2 = 0.0
        else:
            uprev = blocks[-1]["u"]
            cos_t = -float(np.dot(u, uprev))
            if cos_t > 0.999999:
                vj2 = 0.0
            elif cos_t < -0.999999:
                vj2 = 1e30
            else:
                ju = (u - uprev) / np.linalg.norm(u - uprev)
                aj = min(amax[k] / abs(ju[k]) for k in range(2) if abs(ju[k]) > 1e-12)
                sh = math.sqrt(0.5 * (1 - cos_t))
                vj2 = aj * machine.junction_deviation * sh / (1 - sh)
            vj2 = min(vj2, nominal ** 2, blocks[-1]["nominal"] ** 2)
        blocks.append({"u": u, "L": L, "a": a, "nominal": nominal, "max_entry": vj2})
    B = machine.blocks - 1
    entry = [0.0] * (n + 1)
    for j in range(1, n):
        # while block j-1 runs the planner knows blocks j .. j+B-1; the last one ends at rest
        last = min(n, j + B) - 1
        nxt = 0.0
        for m in range(last, j - 1, -1):
            b = blocks[m]
            nxt = min(b["max_entry"], nxt + 2 * b["a"] * b["L"])
        prevb = blocks[j - 1]
        entry[j] = min(nxt, entry[j - 1] + 2 * prevb["a"] * prevb["L"])
    total = 0.0
    for j, b in enumerate(blocks):
        v0, v1, vn, a, L = math.sqrt(entry[j]), math.sqrt(entry[j + 1]), b["nominal"], b["a"], b["L"]
        da, dd = (vn ** 2 - v0 ** 2) / (2 * a), (vn ** 2 - v1 ** 2) / (2 * a)
        if da + dd <= L:
            total += (vn - v0) / a + (vn - v1) / a + (L - da - dd) / vn
        else:
            vp = math.sqrt((2 * a * L + v0 ** 2 + v1 ** 2) / 2)
            total += (vp - v0) / a + (vp - v1) / a
    return total


def test_matches_a_block_by_block_planner_on_random_paths():
    rng = np.random.default_rng(11)
    for trial in range(4):
        n = 150
        steps = rng.normal(size=(n, 2)) * rng.choice([0.2, 2.0, 20.0], size=(n, 1))
        P = np.abs(np.cumsum(steps, axis=0)) + 1.0
        feed = rng.choice([600.0, 1500.0, 3000.0, 9000.0], size=n)
        rapid = rng.random(n) < 0.1
        sync = rng.random(n) < 0.1
        machine = Machine(acceleration=(800.0, 1500.0), max_rate=(5000.0, 8000.0),
                          junction_deviation=0.02, blocks=int(rng.choice([4, 15, 40])))
        got = plan_blocks(P, feed, rapid=rapid, sync_before=sync, machine=machine).total_s
        want = _reference(P, feed, machine, rapid=rapid, sync=sync)
        assert got == pytest.approx(want, rel=1e-9), trial


def test_estimate_agrees_with_the_grbl_emulator_within_five_percent(tmp_path):
    """A laser sheet streamed through the real streamer to the GRBL emulator (its own planner,
    run in scaled real time): the machine time it takes is what the header's estimate says.

    The emulator's clock is machine time: its own wake-up delays on a busy host never become machine
    time (a line counts from when it arrived, a sync from when the buffer ran empty), and the time the
    head stood waiting for a sender that fell behind is measured (``starved_s``) and left out. So the
    comparison is of the planner model against the emulator's planner, not of the host's load.
    """
    from fabricate.artwork import strip_artwork, transform_art
    from fabricate.cutting import cut_files
    from fabricate.gcode import sheet_gcode
    from fabricate.materials import get_material
    from fabricate.nesting import nest_outlines
    from sim.grbl_emulator import GrblEmulator
    from tests.fabricate.strip_fixtures import wavy_strip

    strips = [wavy_strip(150.0, 15.0, 4.0, 200.0, sid=f"h{i}", pitch=15.0) for i in range(2)]
    arts = [strip_artwork(s) for s in strips]
    nest = nest_outlines([a.outline for a in arts], sheet=(600.0, 400.0))
    placed = [transform_art(arts[p.index], p.matrix()) for p in nest.placements]
    machine = Machine(bed=(600.0, 400.0))
    text, summary = sheet_gcode(placed, get_material("card"), machine=machine)
    path = tmp_path / "sheet.gcode"
    path.write_text(text)
    scale = 20.0
    settings = {32: 1, 30: 1000, 110: 6000.0, 111: 6000.0, 120: 1000.0, 121: 1000.0, 11: 0.01,
                130: 600.0, 131: 400.0}
    emu = GrblEmulator(time_scale=scale, settings=settings, baud=None)
    try:
        url = emu.start_socket()
        cut_files([path], port=url)
        moves = [e for e in emu.executed if e.kind == "motion" and e.t_start is not None]
        machine_s = (max(e.t_end for e in moves) - min(e.t_start for e in moves)) * scale
        starved_s = emu.starved_s
    finally:
        emu.close()
    assert len(moves) > 100  # the whole sheet ran
    assert machine_s - starved_s == pytest.approx(summary["estimated_s"], rel=0.05)
