"""Benchmark: the web console stays responsive while a stage computes.

    .venv/bin/python bench/web.py [--target-vertices 6000] [--strips 14] [--json]

Starts ``rig serve --sim`` on a free port with a fresh jobs root, starts a simulated run without a
cut through ``POST /api/jobs`` (no calibration: the simulator's true geometry), keeps a browser's
event stream open (``/api/events?job=ID``) and asks ``GET /api/jobs`` every 50 ms until the job is
``ready_to_cut``. The answers' times are reported per job state; the issue's bound is 200 ms during
a foliation (the job runs in a worker process, so the server's own loop only reads the job store).
Exit status 1 when a GET during the foliation took 200 ms or more.
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

BOUND_MS = 200.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str) -> tuple[float, dict]:
    t = time.perf_counter()
    with urllib.request.urlopen(url, timeout=10) as r:
        body = json.loads(r.read())
    return (time.perf_counter() - t) * 1000.0, body


def _watch_events(url: str, stop: threading.Event) -> None:
    """Read the event stream as a browser would, until ``stop``."""
    with urllib.request.urlopen(url, timeout=30) as r:
        while not stop.is_set() and r.readline():
            pass


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target-vertices", type=int, default=6000)
    parser.add_argument("--strips", type=int, default=14)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    root = Path(__file__).resolve().parents[1]
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        server = subprocess.Popen([sys.executable, "-m", "rig.cli", "serve", "--sim", "--port", str(port),
                                   "--jobs", str(Path(tmp) / "jobs")], env=env, cwd=tmp,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 60
            while True:
                try:
                    _get(base + "/api/jobs")
                    break
                except OSError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.2)
            params = {"name": "bench", "views": 4, "camera_scale": 0.5, "sim_calibration": "truth",
                      "target_vertices": args.target_vertices, "strips": args.strips,
                      "strips_v": args.strips, "cut": False}
            req = urllib.request.Request(base + "/api/jobs", method="POST",
                                         data=json.dumps({"object": "sample:ring", "params": params}).encode(),
                                         headers={"Content-Type": "application/json"})
            urllib.request.urlopen(req, timeout=30).read()
            stop = threading.Event()
            threading.Thread(target=_watch_events, args=(base + "/api/events?job=bench", stop), daemon=True).start()
            times: dict[str, list[float]] = {}
            t0 = time.monotonic()
            while time.monotonic() - t0 < 600:
                ms, body = _get(base + "/api/jobs")
                state = body["jobs"][0]["state"]
                times.setdefault(state, []).append(ms)
                if state in ("ready_to_cut", "done", "fault", "idle") and len(times) > 1:
                    break
                time.sleep(0.05)
            stop.set()
        finally:
            server.terminate()
            server.wait(30)
    report = {state: {"requests": len(v), "median_ms": round(statistics.median(v), 1),
                      "p95_ms": round(sorted(v)[int(0.95 * (len(v) - 1))], 1), "max_ms": round(max(v), 1)}
              for state, v in times.items()}
    foliating = report.get("foliating")
    ok = foliating is not None and foliating["max_ms"] < BOUND_MS
    if args.json:
        print(json.dumps({"bound_ms": BOUND_MS, "ok": ok, "states": report}, indent=2))
    else:
        print(f"GET /api/jobs while a job runs (bound during the foliation: {BOUND_MS:g} ms)")
        for state, r in report.items():
            print(f"  {state:<13} {r['requests']:>4} requests  median {r['median_ms']:6.1f} ms  "
                  f"p95 {r['p95_ms']:6.1f} ms  max {r['max_ms']:6.1f} ms")
        print("ok" if ok else ("no request fell in the foliation" if foliating is None else "TOO SLOW"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
