"""Benchmark: decoding a quarter-frame Gray-code capture (42 images of 640 x 512, a 1024 x 768
projector) with rig.graycode.decode_graycode, against a budget of 2 s on a shared 2-core machine
(OpenCV's own per-pixel loop takes tens of seconds on the same stack).

    .venv/bin/python bench/graycode.py [--repeat 3] [--json]

Exits 1 when the best time is over the budget. (This was a test; a wall-clock bound belongs here,
where a busy machine cannot fail the test suite.)
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from rig.graycode import decode_graycode  # noqa: E402

BUDGET_S = 2.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    size = (1024, 768)
    frames = np.random.default_rng(0).integers(0, 256, size=(42, 512, 640), dtype=np.uint8)
    times = []
    for _ in range(max(args.repeat, 1)):
        t0 = time.perf_counter()
        decode_graycode(frames, size)
        times.append(time.perf_counter() - t0)
    result = {"best_s": min(times), "times_s": times, "budget_s": BUDGET_S, "ok": min(times) < BUDGET_S}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"graycode decode, quarter frame: best {result['best_s']:.3f} s of {len(times)} "
              f"(budget {BUDGET_S:g} s): {'ok' if result['ok'] else 'OVER BUDGET'}")
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
