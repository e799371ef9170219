"""The dashboard's web application (Starlette): the page, its assets, the run as JSON and server-sent events.

Routes
------
``GET /``                  the page (``static/index.html``); its scripts and styles are served from ``/static``.
``GET /api/info``          the run's settings, whether writes are allowed, the endpoint watched.
``GET /api/rows?after=C``  the rows added since cursor ``C`` (all the latest windows without one), as JSON, with
                           ``running``: whether a runtime holds the historian's writer lock now.
``GET /api/stream``        server-sent events: one ``update`` event (the same JSON) whenever rows were added,
                           the event id being the cursor (a reconnecting browser resumes from ``Last-Event-ID``),
                           for other clients; the page itself polls ``/api/rows`` (a request that never ends
                           would keep a headless browser's page from settling).
``POST /api/request``      an operator request ``{"who", "action", "value", "password"}`` (JSON): 403 when
                           writes are off or the request comes from another origin, 401 on a wrong password,
                           429 after too many wrong ones, 400 on a bad value (a reference must be a JSON
                           number: ``"0.2"`` is refused), 201 ``{"id"}`` once inserted
                           into the ``requests`` table (:mod:`pbrlab.live.requests`).

Only a ``Host`` of the loopback address is served (no DNS rebinding); the page allows scripts from
itself only (Content-Security-Policy).
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections import deque
from pathlib import Path

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from ..checks import show
from ..live import requests as live_requests
from .auth import check_hash, verify_password
from .data import Cursor, check_historian, read_since, writer_running

STATIC = Path(__file__).parent / "static"
POLL_S = 0.5
"""How often a stream looks for new rows in the file [s] (wall time)."""
STREAM_S = 300.0
"""A stream ends after this long; the browser reconnects and resumes from its cursor [s]."""
KEEPALIVE_S = 15.0
"""A comment line is sent after this long without an update [s]."""
MAX_FAILURES = 10
"""Wrong passwords in :data:`FAILURE_WINDOW_S` after which writes are refused for a while (429) [count]."""
FAILURE_WINDOW_S = 60.0
_CSP = ("default-src 'none'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data:; "
        "connect-src 'self'; form-action 'none'; frame-ancestors 'none'; base-uri 'none'")
_LOOPBACK = {"127.0.0.1", "localhost", "[::1]", "::1"}


def _json(payload: object, status: int = 200) -> Response:
    return Response(json.dumps(payload, allow_nan=False), status_code=status, media_type="application/json")


def _error(status: int, message: str) -> Response:
    return _json({"error": message}, status)


class _Guard:
    """ASGI middleware: serve loopback Hosts only; security headers on every response."""

    def __init__(self, app: object) -> None:
        self.app = app

    async def __call__(self, scope: dict, receive: object, send: object) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        host = headers.get(b"host", b"").decode("latin-1")
        name = host.rsplit(":", 1)[0] if not host.endswith("]") else host
        if name not in _LOOPBACK:
            await _error(403, f"host {host!r} is not served; open the dashboard at its loopback address")(
                scope, receive, send)
            return

        async def send_secured(message: dict) -> None:
            if message["type"] == "http.response.start":
                message.setdefault("headers", [])
                message["headers"] = [*message["headers"], (b"content-security-policy", _CSP.encode()),
                                      (b"x-content-type-options", b"nosniff"), (b"referrer-policy", b"no-referrer"),
                                      (b"cache-control", b"no-store")]
            await send(message)

        await self.app(scope, receive, send_secured)


def create_app(db: str | Path, *, allow_writes: bool = False, password_hash: str | None = None,
               endpoint: str | None = None, stop: threading.Event | None = None, poll: float = POLL_S) -> Starlette:
    """The dashboard's ASGI application for the historian ``db``.

    Parameters
    ----------
    db : str or Path
        The run's historian (a runtime may be writing it).
    allow_writes : bool
        Accept operator requests (mode, reference); they need ``password_hash``.
    password_hash : str, optional
        A hash of :func:`pbrlab.dashboard.hash_password`.
    endpoint : str, optional
        The OPC UA endpoint of the running controller's reactor, shown on the page (and checked
        against the one the historian records).
    stop : threading.Event, optional
        Set to end the open event streams (at shutdown).
    poll : float
        How often a stream reads the file [s].

    Returns
    -------
    Starlette
        The application.

    Raises
    ------
    ValueError
        ``db`` is missing or not a pbrlab historian, writes without a password, a bad hash or endpoint.
    """
    db = Path(db)
    meta = check_historian(db)
    if allow_writes and password_hash is None:
        raise ValueError("writes need a password: set $PBRLAB_DASHBOARD_PASSWORD or give --password-file")
    if password_hash is not None:
        check_hash(password_hash)
    if endpoint is not None and (not isinstance(endpoint, str) or "://" not in endpoint or "@" in endpoint):
        raise ValueError(f"endpoint = {endpoint!r} is not allowed; allowed: a URL such as opc.tcp://host:4840 "
                         "(without a user name or password)")
    if not (0.01 <= poll <= 10.0):
        raise ValueError(f"poll = {poll!r} s is not allowed; allowed: 0.01 to 10 s")
    stop = stop or threading.Event()
    failures: deque[float] = deque(maxlen=MAX_FAILURES)
    recorded = meta.get("endpoint")
    info = {"db": db.name, "meta": meta, "allow_writes": bool(allow_writes), "endpoint": endpoint,
            "endpoint_mismatch": bool(endpoint and recorded and recorded != endpoint), "poll_s": poll,
            "actions": list(live_requests.ACTIONS)}

    async def index(request: Request) -> Response:
        return FileResponse(STATIC / "index.html", media_type="text/html")

    async def api_info(request: Request) -> Response:
        return _json(info)

    async def api_rows(request: Request) -> Response:
        rows, cur = await run_in_threadpool(read_since, db, Cursor.parse(request.query_params.get("after")))
        return _json({"cursor": str(cur), "running": writer_running(db), **rows})

    async def api_stream(request: Request) -> Response:
        start = Cursor.parse(request.headers.get("last-event-id") or request.query_params.get("after"))

        async def events():
            cur, first, running = start, True, None
            loop = asyncio.get_running_loop()
            end, beat = loop.time() + STREAM_S, loop.time()
            yield "retry: 1000\n\n"
            while not stop.is_set() and loop.time() < end:
                rows, new = await run_in_threadpool(read_since, db, cur)
                now_running = writer_running(db)
                if first or new != cur or now_running != running:
                    cur, first, beat, running = new, False, loop.time(), now_running
                    data = json.dumps({"cursor": str(cur), "running": running, **rows})
                    yield f"id: {cur}\nevent: update\ndata: {data}\n\n"
                elif loop.time() - beat > KEEPALIVE_S:
                    beat = loop.time()
                    yield ": keepalive\n\n"
                await asyncio.sleep(poll)

        return StreamingResponse(events(), media_type="text/event-stream", headers={"x-accel-buffering": "no"})

    async def api_request(request: Request) -> Response:
        if not allow_writes:
            return _error(403, "writes are disabled: this dashboard is read-only (start it with --allow-writes)")
        origin = request.headers.get("origin")
        if origin is not None and origin != f"{request.url.scheme}://{request.headers.get('host', '')}":
            return _error(403, f"a request from origin {origin!r} is refused")
        if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
            return _error(415, "send the request as application/json")
        try:
            body = json.loads(await request.body())
        except (ValueError, RecursionError):  # RecursionError: JSON nested deeper than Python's stack
            body = None
        if not isinstance(body, dict):
            return _error(400, "the request must be a JSON object {who, action, value, password}")
        now = time.monotonic()
        if len(failures) == MAX_FAILURES and now - failures[0] < FAILURE_WINDOW_S:
            return _error(429, "too many wrong passwords; wait a minute")
        if not await run_in_threadpool(verify_password, body.get("password"), password_hash):
            failures.append(now)
            return _error(401, "wrong or missing password")
        value = body.get("value")
        if body.get("action") == "reference" and value != "auto" and (isinstance(value, bool)
                                                                     or not isinstance(value, int | float)):
            return _error(400, f"reference = {show(value)} is not allowed; allowed: a JSON number in kg m^-3 "
                          "(not a string, not a bool), or \"auto\" (back to the runtime's own reference)")
        try:
            who, action, value = live_requests.check_request(body.get("who"), body.get("action"), value)
        except ValueError as exc:
            return _error(400, str(exc))
        try:
            rid = await run_in_threadpool(live_requests.submit, db, who, action, value)
        except ValueError as exc:
            return _error(503, str(exc))
        return _json({"id": rid, "who": who, "action": action, "value": value}, 201)

    routes = [Route("/", index), Route("/api/info", api_info), Route("/api/rows", api_rows),
              Route("/api/stream", api_stream), Route("/api/request", api_request, methods=["POST"]),
              Mount("/static", StaticFiles(directory=STATIC), name="static")]
    app = Starlette(routes=routes)
    app.add_middleware(_Guard)
    return app
