"""The console's web server: Starlette routes on uvicorn, every request through the ``Guard``.

API (``docs/console.md`` section 2; mT, rad, the sensor frame unless a ``frame`` says otherwise):

- ``GET /`` the page; ``GET /static/...`` its assets (a fixed list, nothing else from disk);
- ``GET /api/info`` the scene's shapes, frames, field range and calibration; ``GET /api/state`` the state now;
  ``GET /api/map?B_mT=5`` the directions reached at |B|;
- ``POST /api/field`` ``{"B_mT": [x, y, z], "frame": "sensor", "refine": false}`` answered with the result when
  the arm is there (4xx with ``{"error": one line}`` otherwise); ``POST /api/stop`` answered at once, also while a
  field request moves the arm; ``POST /api/park``;
- ``WS /ws?page=ID`` the state pushed every period; the first page with the token controls Go and Park, the
  others watch (``X-Magtwin-Page`` names the page on its POSTs).
"""
from __future__ import annotations

import asyncio
import json
import re
import socket
from importlib import resources

from magtwin.console.controller import PERIOD_S, Busy, Console
from magtwin.console.security import PAGE_HEADER, Guard
from twin.core.errors import ConfigError, MagtwinError

ASSETS = {"console.js": "text/javascript", "console.css": "text/css",
          "vendor/three-subset.min.js": "text/javascript", "vendor/three-LICENSE.txt": "text/plain"}
MAX_BODY_BYTES = 4096
PAGE_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def _asset(name: str) -> bytes:
    return resources.files("magtwin.console").joinpath("static", name).read_bytes()


def _error(status: int, line: str):
    from starlette.responses import JSONResponse

    return JSONResponse({"error": line}, status_code=status, headers={"Cache-Control": "no-store"})


def _status_of(err: Exception) -> int:
    from bridge.links.robot import RobotError
    from bridge.motion import MotionStopped
    from magtwin.instrument.vector_magnet import FieldUnreachable

    if isinstance(err, Busy | MotionStopped):
        return 409
    if isinstance(err, FieldUnreachable):
        return 422
    if isinstance(err, RobotError):
        return 503
    return 400


class GuardMiddleware:
    """Refuses (403, one line) every HTTP request and WebSocket the ``Guard`` does not let through."""

    def __init__(self, app, guard: Guard):
        self.app, self.guard = app, guard

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        from urllib.parse import parse_qsl

        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        query = dict(parse_qsl(scope.get("query_string", b"").decode("latin-1")))
        method = scope.get("method", "GET")
        refusal = self.guard.refusal(method, headers, query, asset=scope["path"].startswith("/static/"))
        if refusal is None:
            return await self.app(scope, receive, send)
        if scope["type"] == "websocket":
            await send({"type": "websocket.http.response.start", "status": 403,
                        "headers": [(b"content-type", b"text/plain")]})
            return await send({"type": "websocket.http.response.body", "body": refusal.encode()})
        return await _error(403, refusal)(scope, receive, send)


def _no_store(body, status: int = 200):
    from starlette.responses import JSONResponse

    return JSONResponse(body, status_code=status, headers={"Cache-Control": "no-store"})


async def _body_of(request) -> dict:
    """A POST's JSON object (at most MAX_BODY_BYTES, sent as application/json), or ConfigError."""
    if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
        raise ConfigError("the request body is JSON: send Content-Type: application/json")
    raw = await request.body()
    if len(raw) > MAX_BODY_BYTES:
        raise ConfigError(f"the request body is at most {MAX_BODY_BYTES} bytes")
    try:
        body = json.loads(raw or b"{}")
    except (ValueError, UnicodeDecodeError):
        raise ConfigError("the request body is not JSON") from None
    if not isinstance(body, dict):
        raise ConfigError("the request body is a JSON object")
    return body


class Routes:
    """The handlers of one console; every one behind the ``GuardMiddleware``."""

    def __init__(self, console: Console, guard: Guard):
        self.console, self.guard = console, guard

    async def page(self, request):
        from starlette.responses import Response

        return Response(_asset("index.html"), media_type="text/html", headers={"Cache-Control": "no-store"})

    async def asset(self, request):
        from starlette.responses import Response

        name = request.path_params["name"]
        if name not in ASSETS:
            return _error(404, f"no asset {name!r:.60}: the console serves only its page's own files")
        return Response(_asset(name), media_type=ASSETS[name])

    async def info(self, request):
        return _no_store(self.console.info())

    async def state(self, request):
        return _no_store(self.console.state())

    async def field_map(self, request):
        from starlette.concurrency import run_in_threadpool

        try:
            magnitude = float(request.query_params.get("B_mT", "5"))
            return _no_store(await run_in_threadpool(self.console.field_map, magnitude))
        except ValueError:
            return _error(400, "B_mT is a number of mT")
        except MagtwinError as err:
            return _error(_status_of(err), _line(err))

    def watching(self, request) -> str | None:
        """None when this request may move the arm; else why not (a page that watches another's control)."""
        if "origin" not in request.headers:
            return None  # a script with the token, not a page
        page_id = request.headers.get(PAGE_HEADER, "")
        if PAGE_ID.match(page_id) and self.console.claim(page_id):
            return None
        return "another page controls the arm: this one watches (close that page to take over)"

    async def field(self, request):
        from starlette.concurrency import run_in_threadpool

        try:
            body = await _body_of(request)
            unknown = set(body) - {"B_mT", "frame", "refine"}
            if unknown:
                raise ConfigError(f"unknown keys {sorted(unknown)}: a field request has B_mT, frame and refine")
            if self.watching(request):
                return _error(409, self.watching(request))
            return _no_store(await run_in_threadpool(self.console.go, body.get("B_mT"), body.get("frame", "sensor"),
                                                     body.get("refine", False)))
        except MagtwinError as err:
            return _error(_status_of(err), _line(err))

    async def stop(self, request):
        from starlette.concurrency import run_in_threadpool

        return _no_store(await run_in_threadpool(self.console.stop))

    async def park(self, request):
        from starlette.concurrency import run_in_threadpool

        if self.watching(request):
            return _error(409, self.watching(request))
        try:
            return _no_store(await run_in_threadpool(self.console.park))
        except MagtwinError as err:
            return _error(_status_of(err), _line(err))

    async def stream(self, websocket):
        """The state pushed at every new watcher reading; this page controls the arm while no other does."""
        from starlette.websockets import WebSocketDisconnect

        page_id = websocket.query_params.get("page", "")
        if not PAGE_ID.match(page_id):
            await websocket.close(code=1008)
            return
        await websocket.accept()
        may_control, last = self.guard.token_ok(websocket.query_params.get("token")), -1
        try:
            while True:
                current = self.console.state()
                if current["seq"] != last:
                    mine = self.console.claim(page_id) if may_control else False
                    await websocket.send_text(json.dumps({**current, "you_control": mine}))
                    last = current["seq"]
                await asyncio.sleep(PERIOD_S / 2)
        except (WebSocketDisconnect, RuntimeError, OSError):
            pass
        finally:
            self.console.release(page_id)


def build_app(console: Console, guard: Guard):
    """The Starlette application of ``console`` behind ``guard``."""
    from starlette.applications import Starlette
    from starlette.routing import Route, WebSocketRoute

    r = Routes(console, guard)
    routes = [Route("/", r.page), Route("/static/{name:path}", r.asset), Route("/api/info", r.info),
              Route("/api/state", r.state), Route("/api/map", r.field_map),
              Route("/api/field", r.field, methods=["POST"]), Route("/api/stop", r.stop, methods=["POST"]),
              Route("/api/park", r.park, methods=["POST"]), WebSocketRoute("/ws", r.stream)]
    return GuardMiddleware(Starlette(routes=routes), guard)


def _line(err: Exception) -> str:
    return " ".join(str(err).split())[:600] or type(err).__name__


def listen(host: str, port: int) -> socket.socket:
    """A listening socket on host:port (port 0: a free one), or ConfigError in one line."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    try:
        return socket.create_server((host, port), family=family)
    except OSError as err:
        raise ConfigError(f"--bind {host}:{port}: cannot listen there ({err.strerror or err}); give a free port "
                          f"on an address of this machine") from None


def serve(console: Console, guard: Guard, sock: socket.socket) -> None:
    """Serve until Ctrl-C (or SIGTERM) on the listening ``sock``."""
    import uvicorn

    config = uvicorn.Config(build_app(console, guard), log_level="warning", access_log=False, ws="websockets-sansio",
                            lifespan="off", timeout_graceful_shutdown=2)
    uvicorn.Server(config).run(sockets=[sock])
