"""The web console's application: :func:`create_app` wires the console, the guard and the routes."""
from __future__ import annotations

import contextlib

from starlette.applications import Starlette

from geometry.errors import LeafweaveError

from . import api, pages
from .auth import GuardMiddleware
from .console import Console
from .errors import leafweave_error


def create_app(console: Console, *, token: str | None = None, local: bool = True) -> Starlette:
    """The ASGI app serving ``console``. ``token``: required on every request but the login
    (None: no token, for a loopback address); ``local``: the Host header must be a loopback name."""

    @contextlib.asynccontextmanager
    async def lifespan(app):
        console.open()
        try:
            yield
        finally:
            console.close()

    app = Starlette(routes=[*api.ROUTES, *pages.ROUTES], lifespan=lifespan,
                    exception_handlers={LeafweaveError: leafweave_error})
    app.state.console = console
    guard = GuardMiddleware(app.router, token=token, local=local)
    app.state.guard = guard
    app.add_middleware(GuardMiddleware, token=token, local=local)
    return app
