"""The HTML pages: the jobs, one job, the login. Plain templates; the script in ``static/`` fills
them from the API and keeps them live from the event stream."""
from __future__ import annotations

from pathlib import Path
from urllib.parse import parse_qs

from starlette.responses import RedirectResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles
from starlette.templating import Jinja2Templates

from .auth import COOKIE

HERE = Path(__file__).parent
templates = Jinja2Templates(directory=str(HERE / "templates"))


async def jobs_page(request):
    return templates.TemplateResponse(request, "jobs.html", {"sim": request.app.state.console.sim})


async def job_page(request):
    return templates.TemplateResponse(request, "job.html", {"job_id": request.path_params["job"]})


async def login_page(request):
    if request.method == "GET":
        return templates.TemplateResponse(request, "login.html", {"next": request.query_params.get("next", "/"),
                                                                   "wrong": False})
    # the form is urlencoded: parsed here rather than through python-multipart for two fields
    form = parse_qs((await request.body()).decode("utf-8", "replace"))
    token, target = form.get("token", [""])[0], form.get("next", ["/"])[0]
    guard = request.app.state.guard
    if guard.token is None or guard.authorised({"authorization": f"Bearer {token}"}):
        target = target if target.startswith("/") and not target.startswith("//") else "/"
        response = RedirectResponse(target, status_code=303)
        if guard.token is not None:
            response.set_cookie(COOKIE, token, httponly=True, samesite="strict")
        return response
    return templates.TemplateResponse(request, "login.html", {"next": target, "wrong": True}, status_code=401)


ROUTES = [
    Route("/", jobs_page),
    Route("/jobs/{job}", job_page),
    Route("/login", login_page, methods=["GET", "POST"]),
    Mount("/static", StaticFiles(directory=str(HERE / "static")), name="static"),
]
