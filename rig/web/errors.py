"""Errors meant for a person (:mod:`geometry.errors`) as HTTP answers: the exit codes' meaning
carried over (docs/WEB.md)."""
from __future__ import annotations

from geometry.errors import DeviceError, InputError, JobStateError, LeafweaveError, SafetyStop
from starlette.responses import JSONResponse

#: Exit code class -> HTTP status: bad input 400, job state 409, safety stop (an open interlock)
#: 423 Locked, a device that failed or does not answer 503.
STATUS = {InputError: 400, JobStateError: 409, SafetyStop: 423, DeviceError: 503}


class NotFound(LeafweaveError):
    """No such job or file (404)."""

    exit_code = 3


def http_status(exc: LeafweaveError) -> int:
    if isinstance(exc, NotFound):
        return 404
    for cls, status in STATUS.items():
        if isinstance(exc, cls):
            return status
    return 500


async def leafweave_error(request, exc: LeafweaveError) -> JSONResponse:
    status = http_status(exc)
    return JSONResponse({"error": str(exc), "kind": type(exc).__name__, "status": status}, status_code=status)
