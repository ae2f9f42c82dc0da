"""The Starlette application and the server behind ``truss-des ui``.

Security is by construction rather than by care in each page:

* read-only: every page reads through :func:`truss_des.db.database.reading` (the database's
  read-only connection), the SQL box through the query guard of ``truss-des query``
  (:func:`truss_des.db.query.run_query`), and every route answers GET (and HEAD) only;
* escaped: templates are rendered by Jinja2 with autoescaping on for every template, figures travel as
  JSON inside ``<script type="application/json">`` (``<``, ``>`` and ``&`` escaped by ``tojson``), and
  the Content-Security-Policy allows scripts only from this server's own files — so even a value that
  slipped through unescaped could not run as a script;
* local: the server binds to 127.0.0.1 unless told otherwise, and answers only requests addressed to
  the host it was started on (a web page elsewhere cannot reach it through DNS rebinding);
* offline: Plotly's JavaScript is served from the installed ``plotly`` package, never from a CDN.

Errors are pages: a URL naming something the database does not hold is a 404 page, a bad filter a 400
page, a database that cannot be read a 503 page with the library's message; never a traceback.
"""

from __future__ import annotations

import ipaddress
import signal
import socket
import sys
import threading
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

from jinja2 import Environment, FileSystemLoader, pass_context
from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, PlainTextResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles
from starlette.templating import Jinja2Templates

from truss_des.db.database import Database, Target, reading
from truss_des.errors import StoreError
from truss_des.ui import routes

HERE = Path(__file__).resolve().parent
SECURITY_HEADERS = {
    # scripts only from this server (no inline script, no eval); Plotly sets inline styles
    "content-security-policy": "default-src 'none'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
                               "img-src 'self' data:; font-src 'self' data:; connect-src 'self'; "
                               "base-uri 'none'; form-action 'self'; frame-ancestors 'none'",
    "x-content-type-options": "nosniff",
    "referrer-policy": "no-referrer",
    "x-frame-options": "DENY",
}
# pages show a database that may still be growing: never cached; the static files (Plotly's 4.8 MB
# included) are the installed package's: cached, so that each page does not load and parse Plotly again
PAGE_CACHE = "no-store"
STATIC_CACHE = "public, max-age=86400"


def plotly_js() -> Path:
    """The minified Plotly.js bundled with the installed ``plotly`` Python package."""
    path = Path(str(resources.files("plotly") / "package_data" / "plotly.min.js"))
    if not path.is_file():  # pragma: no cover - a broken plotly installation
        raise StoreError("the installed plotly package has no package_data/plotly.min.js; reinstall it: "
                         "pip install --force-reinstall 'truss-des[ui]'")
    return path


class SecurityHeaders:
    """Pure ASGI middleware adding :data:`SECURITY_HEADERS` to every HTTP response."""

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def with_headers(message: dict) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {name.lower() for name, _ in headers}
                cache = STATIC_CACHE if scope["path"].startswith("/static/") else PAGE_CACHE
                for name, value in (*SECURITY_HEADERS.items(), ("cache-control", cache)):
                    if name.encode() not in present:
                        headers.append((name.encode(), value.encode()))
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, with_headers)


def _templates() -> Jinja2Templates:
    environment = Environment(loader=FileSystemLoader(str(HERE / "templates")), autoescape=True,
                              trim_blocks=True, lstrip_blocks=True)
    environment.filters["fmt"] = _format
    environment.globals["url_for"] = _path_for  # paths, not absolute URLs: links never name a host
    return Jinja2Templates(env=environment)


@pass_context
def _path_for(context: Any, name: str, /, **params: Any) -> str:
    return str(context["request"].app.url_path_for(name, **params))


def _format(value: Any) -> str:
    """A cell: empty for NULL, floats to 6 significant digits, booleans as yes/no."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def create_app(target: Target, *, allowed_hosts: list[str] | None = None) -> Starlette:
    """The dashboard over ``target``, opened read-only per request. ``allowed_hosts``: the Host headers
    to answer (the server passes its own address); None answers any (for tests' clients)."""
    database = Database.of(target)
    templates = _templates()
    board = routes.Dashboard(database, templates)
    static = StaticFiles(directory=str(HERE / "static"))
    plotly = plotly_js()

    def plotly_route(request: Request) -> Response:
        return FileResponse(plotly, media_type="text/javascript")

    def error_page(request: Request, exc: Exception) -> Response:
        if isinstance(exc, HTTPException):
            status, message = exc.status_code, exc.detail
            if status == 404 and not isinstance(exc, routes.NotFound):
                message = f"no page at {request.url.path}"
        elif isinstance(exc, StoreError):
            status, message = 503, str(exc)
        else:
            status, message = 500, f"internal error ({type(exc).__name__}); see the server's output"
            print(f"truss-des ui: {request.url.path}: {type(exc).__name__}: {exc}", file=sys.stderr)
        title = {404: "not found", 405: "method not allowed", 503: "database unavailable"}.get(status, "error")
        if request.url.path.startswith("/static/"):
            return PlainTextResponse(message, status_code=status)
        return templates.TemplateResponse(request, "error.html", {"title": title, "message": message,
                                                                  "database": database.label},
                                          status_code=status)

    page_routes = [
        Route("/", routes.home, name="home"),
        Route("/runs", routes.runs, name="runs"),
        Route("/run/{run_id:int}", routes.run, name="run"),
        Route("/run/{run_id:int}/strengths.json", routes.run_strengths, name="run_strengths"),
        Route("/run/{run_id:int}/iteration/{number:int}", routes.iteration, name="iteration"),
        Route("/run/{run_id:int}/iteration/{number:int}/audit.json", routes.iteration_json, name="audit_json"),
        Route("/sweeps", routes.sweeps, name="sweeps"),
        Route("/sweep/{sweep_id:int}", routes.sweep, name="sweep"),
        Route("/compare", routes.compare, name="compare"),
        Route("/query", routes.query, name="query"),
        Route("/static/plotly.min.js", plotly_route, name="plotly"),
        Mount("/static", app=static, name="static"),
    ]
    middleware = [Middleware(SecurityHeaders)]
    if allowed_hosts is not None:
        middleware.append(Middleware(TrustedHostMiddleware, allowed_hosts=allowed_hosts))
    app = Starlette(routes=page_routes, middleware=middleware,
                    exception_handlers={HTTPException: error_page, StoreError: error_page, Exception: error_page})
    app.state.board = board
    return app


# -- the server ------------------------------------------------------------------------------------

def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def bind(host: str, port: int) -> socket.socket:
    """A listening socket on ``host``:``port`` (0: a free port); OSError says why it cannot be had."""
    infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    family, _, _, _, address = infos[0]
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
        sock.listen(128)
    except OSError:
        sock.close()
        raise
    sock.set_inheritable(True)
    return sock


def address(sock: socket.socket) -> str:
    host, port = sock.getsockname()[:2]
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/"


def check_database(target: Target) -> Database:
    """The database, shown to be readable at this version's schema before anything is served."""
    database = Database.of(target)
    with reading(database):
        pass
    return database


def serve(target: Target, sock: socket.socket, *, host: str) -> None:
    """Serve the dashboard on the bound ``sock`` until Ctrl-C or SIGTERM; returns after a clean stop."""
    import uvicorn

    database = Database.of(target)
    allowed = None if not is_loopback(host) else ["127.0.0.1", "localhost", "::1", "[::1]", host]
    app = create_app(database, allowed_hosts=allowed)
    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off",
                            timeout_graceful_shutdown=3, server_header=False)
    server = uvicorn.Server(config)
    # uvicorn stops gracefully on SIGINT and SIGTERM, then raises the signal again for the handler that
    # was there before; for SIGTERM that would be the default one, which kills the process (exit -15)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:  # the signal it stopped on, raised again once it has stopped
        pass
    finally:
        sock.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt
