"""The event stream (``GET /api/events[?job=ID]``): server-sent events of state changes and progress.

The server looks at the job store a few times a second (it is shared with other processes: a
worker, or ``rig run`` in a terminal, so polling is the one way to see every change) and sends:

- ``jobs``: the jobs' rows (:func:`rig.web.documents.job_row`) whenever one of them changed;
- ``job``: with ``?job=ID``, that job's ``rig status --json`` document when it changed;
- ``live``: with ``?job=ID``, its progress, laser position and pictures when they changed;
- ``station``: the interlocks and whether a frame is being traced, when they changed.

Each event's data is JSON. A comment line every 15 s keeps proxies from closing a quiet stream.
"""
from __future__ import annotations

import asyncio
import json
import time

from starlette.concurrency import run_in_threadpool
from starlette.responses import StreamingResponse

POLL_S = 0.3
KEEPALIVE_S = 15.0


def _snapshot(console, job_id):
    from .documents import job_row, job_status
    from .live import live

    out = {"jobs": {"jobs": [job_row(j) for j in console.store.jobs()]},
           "station": {"interlocks": {k: v for k, v in console.interlocks.items() if k != "at"},
                       "framing": console.framing, "running": console.running()}}
    if job_id is not None:
        try:
            job = console.store.job(job_id)
        except Exception:
            return out
        out["job"] = job_status(job)
        out["live"] = live(job)
    return out


async def event_stream(request):
    console = request.app.state.console
    job_id = request.query_params.get("job")

    async def events():
        sent: dict[str, str] = {}
        last = time.monotonic()
        while not await request.is_disconnected():
            snapshot = await run_in_threadpool(_snapshot, console, job_id)
            for name, data in snapshot.items():
                text = json.dumps(data, default=str)
                if sent.get(name) != text:
                    sent[name] = text
                    last = time.monotonic()
                    yield f"event: {name}\ndata: {text}\n\n"
            if time.monotonic() - last > KEEPALIVE_S:
                last = time.monotonic()
                yield ": keepalive\n\n"
            await asyncio.sleep(POLL_S)

    return StreamingResponse(events(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
