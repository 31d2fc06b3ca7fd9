"""Benchmark: streaming many short moves to GRBL, character counting against send-and-wait.

A laser job of 5,000 short segments (0.5 mm chords of 20 mm circles at 3000 mm/min: about 10 ms of
motion each) is streamed to the GRBL emulator over a serial line with a realistic latency (5 ms each
way, as a USB-serial adapter's latency timer gives, and 115200 baud). The emulator runs in real time.

For each protocol it reports the wall time, the emulator's planner starvation count (times the head
had to stop because the next block had not arrived) and the time spent starved, next to the motion
time the planner model (fabricate.planner.plan_blocks) predicts for an always-full buffer.

    .venv/bin/python bench/stream.py                 # both protocols, 5,000 segments (about 2 min)
    .venv/bin/python bench/stream.py --segments 1000 --latency 0.008
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fabricate.drivers.grbl import Grbl, clean_line  # noqa: E402
from sim.grbl_emulator import GrblEmulator  # noqa: E402


def circle_job(segments: int, *, chord: float, radius: float, feed: float):
    """(line_no, text) of ``segments`` chords around circles, and their points for the planner model."""
    step = chord / radius
    points = []
    lines = ["G21G90", "M4S300", f"F{feed:g}", f"G1X{radius + 30:.3f}Y30.000"]
    points.append((radius + 30.0, 30.0))
    for k in range(1, segments + 1):
        x, y = 30.0 + radius * math.cos(k * step), 30.0 + radius * math.sin(k * step)
        lines.append(f"G1X{x:.3f}Y{y:.3f}")
        points.append((x, y))
    lines.append("M5")
    return [(i + 1, clean_line(t)) for i, t in enumerate(lines)], points


def run(mode: str, job, *, latency: float, baud: int, time_scale: float) -> dict:
    emu = GrblEmulator(time_scale=time_scale, latency_s=latency, baud=baud, settings={32: 1})
    url = emu.start_socket()
    try:
        with Grbl(url, welcome_timeout=2.0) as grbl:
            grbl.handshake()
            t0 = time.monotonic()
            grbl.stream(job, mode=mode)
            grbl.wait_idle(None)
            wall = time.monotonic() - t0
        snap = emu.snapshot()
        executed = [e.text for e in emu.executed_lines()]
        return {"mode": mode, "wall_s": wall, "machine_s": wall * time_scale,
                "starvations": snap["starvations"], "starved_s": snap["starved_s"],
                "max_rx_used": snap["max_rx_used"], "rx_overflows": snap["rx_overflows"],
                "lines_match": executed == [t for _, t in job]}
    finally:
        emu.close()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--segments", type=int, default=5000)
    parser.add_argument("--chord", type=float, default=0.5, help="segment length, mm")
    parser.add_argument("--radius", type=float, default=20.0)
    parser.add_argument("--feed", type=float, default=3000.0, help="mm/min")
    parser.add_argument("--latency", type=float, default=0.005, help="one-way serial latency, s")
    parser.add_argument("--baud", type=int, default=115200)
    parser.add_argument("--time-scale", type=float, default=1.0, help="emulator machine-time speed-up")
    parser.add_argument("--modes", default="count,wait")
    parser.add_argument("--json", metavar="FILE", help="also write the results here")
    args = parser.parse_args(argv)

    job, points = circle_job(args.segments, chord=args.chord, radius=args.radius, feed=args.feed)
    try:
        from fabricate.planner import plan_blocks

        model_s = plan_blocks(points, args.feed).total_s
    except ImportError:  # the planner model is another module's; the benchmark stands without it
        model_s = None
    print(f"{args.segments} segments of {args.chord} mm at {args.feed:g} mm/min, latency {args.latency * 1e3:g} ms "
          f"each way, {args.baud} baud, time scale {args.time_scale:g}")
    if model_s is not None:
        print(f"planner model (never starved): {model_s:.2f} s of motion")
    results = []
    for mode in args.modes.split(","):
        r = run(mode, job, latency=args.latency, baud=args.baud, time_scale=args.time_scale)
        results.append(r)
        name = {"count": "character counting", "wait": "send-and-wait"}.get(mode, mode)
        print(f"{name:>19}: {r['machine_s']:8.2f} s machine time ({r['wall_s']:.2f} s wall), "
              f"{r['starvations']:5d} starvations ({r['starved_s']:.2f} s stopped), "
              f"RX peak {r['max_rx_used']} B, overflows {r['rx_overflows']}, lines intact: {r['lines_match']}")
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "model_s": model_s, "results": results}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
