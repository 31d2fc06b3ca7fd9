"""The JSON API under ``/api/`` (docs/WEB.md): what the pages use, and what a script may use."""
from __future__ import annotations

import json

from starlette.concurrency import run_in_threadpool
from starlette.responses import FileResponse, JSONResponse
from starlette.routing import Route

from geometry.errors import InputError

from . import live as _live
from .errors import NotFound
from .documents import job_row, job_status
from .events import event_stream


def _console(request):
    return request.app.state.console


def _job(request):
    store = _console(request).store
    job_id = request.path_params["job"]
    try:
        return store.job(job_id)
    except InputError:
        raise NotFound(f"no job {job_id!r}") from None


async def list_jobs(request):
    jobs = await run_in_threadpool(lambda: [job_row(j) for j in _console(request).store.jobs()])
    return JSONResponse({"jobs": jobs})


async def get_job(request):
    job = _job(request)
    return JSONResponse(await run_in_threadpool(job_status, job))


async def get_live(request):
    job = _job(request)
    data = await run_in_threadpool(_live.live, job)
    data["interlocks"] = _console(request).interlocks
    data["framing"] = _console(request).framing
    return JSONResponse(data)


async def get_station(request):
    console = _console(request)
    return JSONResponse({"interlocks": console.interlocks, "framing": console.framing, "sim": console.sim,
                         "running": console.running()})


async def get_sheets(request):
    job = _job(request)
    return JSONResponse({"sheets": _live.sheet_files(job), "size": job.params.get("sheet")})


async def get_toolpath(request):
    job = _job(request)
    files = _live.sheet_files(job)
    n = request.path_params["n"]
    if not 1 <= n <= len(files):
        raise NotFound(f"job {job.id} has no sheet {n}")
    return JSONResponse(await run_in_threadpool(_live.toolpath, job.dir / files[n - 1]))


async def get_file(request):
    """A picture of the job folder (only the ones :func:`rig.web.live.pictures` lists)."""
    job = _job(request)
    rel = request.path_params["path"]
    if rel not in {p["path"] for p in _live.pictures(job)}:
        raise NotFound(f"job {job.id} has no picture {rel!r}")
    return FileResponse(job.dir / rel, media_type="image/png")


async def _body(request) -> dict:
    raw = await request.body()
    if not raw:
        return {}
    try:
        body = json.loads(raw)
    except ValueError as exc:
        raise InputError(f"the request body is not JSON: {exc}") from None
    if not isinstance(body, dict):
        raise InputError("the request body must be a JSON object")
    return body


async def start_job(request):
    body = await _body(request)
    params = body.get("params") or {}
    if not isinstance(params, dict):
        raise InputError('"params" must be an object of job parameters')
    job = await run_in_threadpool(_console(request).start, body.get("object"), params)
    return JSONResponse({"id": job.id}, status_code=201)


def _action(name):
    async def act(request):
        job = _job(request)
        console = _console(request)
        if name == "frame":
            body = await _body(request)
            result = await run_in_threadpool(console.frame, job, int(body.get("sheet", 1)))
            return JSONResponse({"job": job.id, "framed": result["extent"], "lines": result["lines"]})
        result = await run_in_threadpool(getattr(console, name), job)
        return JSONResponse({"job": job.id, "action": name, "state": job.state.value, **(result or {})})
    return act


ROUTES = [
    Route("/api/jobs", list_jobs, methods=["GET"]),
    Route("/api/jobs", start_job, methods=["POST"]),
    Route("/api/events", event_stream, methods=["GET"]),
    Route("/api/station", get_station, methods=["GET"]),
    Route("/api/jobs/{job}", get_job, methods=["GET"]),
    Route("/api/jobs/{job}/live", get_live, methods=["GET"]),
    Route("/api/jobs/{job}/sheets", get_sheets, methods=["GET"]),
    Route("/api/jobs/{job}/sheets/{n:int}", get_toolpath, methods=["GET"]),
    Route("/api/jobs/{job}/files/{path:path}", get_file, methods=["GET"]),
    *[Route(f"/api/jobs/{{job}}/{name}", _action(name), methods=["POST"])
      for name in ("pause", "resume", "abort", "frame")],
]
