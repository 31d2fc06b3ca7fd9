"""Who may use the console: local by default, a token for any other address, same-origin POSTs.

- Served on a loopback address (the default, 127.0.0.1) the console needs no token: only this
  machine can reach it. The Host header must then name a loopback host too, so a web page on
  another site cannot reach it through a rebound DNS name.
- Served on any other address it needs a token, generated on the first start, printed once, and
  kept in the station's configuration folder (``web-token``, mode 0600). Every request but the
  login carries it: ``Authorization: Bearer TOKEN``, or the cookie the login page sets.
- Every POST (start, pause, resume, abort, frame) must come from the console's own origin: an
  ``Origin`` (or, without one, ``Sec-Fetch-Site``) naming another site is refused (403).
"""
from __future__ import annotations

import hmac
import ipaddress
import os
import secrets
from pathlib import Path
from urllib.parse import urlsplit

from starlette.responses import JSONResponse, PlainTextResponse, RedirectResponse

TOKEN_FILE = "web-token"
COOKIE = "leafweave_token"
LOGIN_PATHS = ("/login",)
LOOPBACK_NAMES = ("localhost",)


def is_loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def config_folder(config) -> Path:
    """The station's configuration folder: the configuration file's, or ~/.config/leafweave for
    the packaged default (the package folder is no place for a secret)."""
    from ..config import DEFAULT_PATH

    path = Path(config.path)
    if path.resolve() == Path(DEFAULT_PATH).resolve():
        base = os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config"
        return Path(base) / "leafweave"
    return path.resolve().parent


def load_or_create_token(folder: Path) -> tuple[str, bool]:
    """The token in ``folder/web-token``; created (mode 0600) when missing. Returns (token, created)."""
    path = Path(folder) / TOKEN_FILE
    if path.exists():
        if path.stat().st_mode & 0o077:
            os.chmod(path, 0o600)  # someone loosened it: a token others can read is no token
        return path.read_text(encoding="ascii").strip(), False
    path.parent.mkdir(parents=True, exist_ok=True)
    token = secrets.token_urlsafe(32)
    # O_EXCL with the mode given at creation: the file is never readable by others, not even briefly
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(token + "\n")
    return token, True


def _host_name(host_header: str) -> str:
    return urlsplit(f"//{host_header}").hostname or ""


class GuardMiddleware:
    """ASGI middleware applying the rules of this module to every HTTP request."""

    def __init__(self, app, *, token: str | None, local: bool):
        self.app, self.token, self.local = app, token, local

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        refusal = self.refusal(scope, headers)
        if refusal is not None:
            return await refusal(scope, receive, send)
        return await self.app(scope, receive, send)

    def refusal(self, scope, headers):
        path, method = scope["path"], scope["method"]
        host = headers.get("host", "")
        if self.local and not is_loopback(_host_name(host)):
            return PlainTextResponse("this console answers to localhost only", status_code=403)
        if method not in ("GET", "HEAD", "OPTIONS") and not same_origin(headers, host):
            return JSONResponse({"error": "cross-origin request refused", "status": 403}, status_code=403)
        if self.token is not None and path not in LOGIN_PATHS and not self.authorised(headers):
            if method == "GET" and not path.startswith("/api/"):
                return RedirectResponse(f"/login?next={path}", status_code=303) if path != "/favicon.ico" \
                    else PlainTextResponse("token needed", status_code=401)
            return JSONResponse({"error": "a token is needed (see the server's first start)", "status": 401},
                                status_code=401, headers={"WWW-Authenticate": "Bearer"})
        return None

    def authorised(self, headers) -> bool:
        given = None
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            given = auth[7:].strip()
        else:
            for part in headers.get("cookie", "").split(";"):
                name, _, value = part.strip().partition("=")
                if name == COOKIE:
                    given = value
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())


def same_origin(headers, host: str) -> bool:
    """True unless the request says it comes from another site."""
    origin = headers.get("origin")
    if origin is not None:
        return origin != "null" and urlsplit(origin).netloc == host
    # No Origin: a non-browser client (curl, scripts), or an old browser; Sec-Fetch-Site tells
    # a cross-site browser request even then.
    return headers.get("sec-fetch-site", "same-origin") in ("same-origin", "none")
