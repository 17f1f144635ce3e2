"""The console's ASGI application: the page, its files, JSON reads and one WebSocket per browser.

One browser controls the device, every other one watches (read-only).  The first page that
connects takes control; when it goes, the next page may take it.  Every command arrives on the
WebSocket and is refused unless it comes from the controlling page.

The controlling page answers every live frame (``{"t": "ack"}``).  When its WebSocket closes
(tab closed, reload, browser gone: the kernel closes the socket at once) the console stops the
motion at once (controlled stop and hold, then the motors off); a page that stays connected but
stops answering for ``client_timeout_s`` is treated the same way.

Safe defaults: the server binds to localhost; any other address needs a token (``token``), which
every request must carry (``?token=`` once, then a cookie).  On localhost the Host header and the
WebSocket's Origin must be local too, so that no other web site can drive the device through the
browser.  Every file the page loads is package data: nothing comes from, or goes to, another host.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import itertools
import json
import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Awaitable, Callable

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from ..errors import FivebarError
from .controller import Controller

STATIC_DIR = Path(__file__).resolve().parent / "static"
LOCAL_HOSTS = {"127.0.0.1", "localhost", "::1", "[::1]"}
TOKEN_COOKIE = "fivebar_console_token"
#: Content-Security-Policy of every response: the page may load and connect to its own origin only.
CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
       "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'self'")

#: command name -> handler(hub, client, args) returning a message; the catalogue of what a page can ask
Handler = Callable[["Hub", "Client", dict[str, Any]], Awaitable[str]]


def is_local_host(host: str) -> bool:
    """True for the loopback names and addresses (127.0.0.0/8, ::1, localhost)."""
    h = host.strip().lower()
    return h in LOCAL_HOSTS or h.startswith("127.")


@dataclass
class Client:
    """One browser's WebSocket."""

    id: int
    ws: WebSocket
    queue: asyncio.Queue = field(default_factory=lambda: asyncio.Queue(maxsize=16))
    last_seen_s: float = field(default_factory=time.monotonic)
    connected_s: float = field(default_factory=time.monotonic)


class Hub:
    """The browsers, who controls, and the pushes: live frames at ``live_hz``, status on change."""

    def __init__(self, controller: Controller, *, live_hz: float = 30.0, client_timeout_s: float = 0.5,
                 services: Any = None) -> None:
        self.controller = controller
        self.live_hz = float(live_hz)
        self.client_timeout_s = float(client_timeout_s)
        self.services = services
        self.clients: dict[int, Client] = {}
        self.controller_id: int | None = None
        self._ids = itertools.count(1)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._status_due: asyncio.Event | None = None
        self._tasks: list[asyncio.Task] = []
        self.live_seq = 0
        self.drops: list[dict[str, Any]] = []   # controlling pages lost: when, how, what was done
        #: (host ns at receipt, command, client, the page's click time in epoch ms or None)
        self.received: deque[tuple[int, str, int, float | None]] = deque(maxlen=256)
        self.commands: dict[str, Handler] = dict(COMMANDS)

    # -- lifetime --------------------------------------------------------------------------
    async def startup(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._status_due = asyncio.Event()
        self.controller.on_change = self._changed_threadsafe
        self._tasks = [asyncio.create_task(self._live_loop()), asyncio.create_task(self._status_loop()),
                       asyncio.create_task(self._watchdog())]

    async def shutdown(self) -> None:
        for t in self._tasks:
            t.cancel()
        self.controller.on_change = None

    def _changed_threadsafe(self) -> None:
        loop, ev = self._loop, self._status_due
        if loop is not None and ev is not None and not loop.is_closed():
            loop.call_soon_threadsafe(ev.set)

    # -- sending ---------------------------------------------------------------------------
    def _post(self, client: Client, msg: dict[str, Any] | str) -> None:
        """Queue ``msg`` (a dict, or its JSON already encoded) for the page's sender task."""
        data = msg if isinstance(msg, str) else json.dumps(msg, separators=(",", ":"))
        try:
            client.queue.put_nowait(data)
        except asyncio.QueueFull:   # a slow page: drop its oldest frame, never block the others
            try:
                client.queue.get_nowait()
            except asyncio.QueueEmpty:
                pass
            client.queue.put_nowait(data)

    def status_for(self, client: Client | None) -> dict[str, Any]:
        st = dict(self.controller.status)
        st["t"] = "status"
        st["role"] = "control" if client is not None and client.id == self.controller_id else "view"
        st["controller_present"] = self.controller_id is not None
        st["viewers"] = len(self.clients)
        return st

    async def _status_loop(self) -> None:
        assert self._status_due is not None
        while True:
            await self._status_due.wait()
            self._status_due.clear()
            self.broadcast_status()
            await asyncio.sleep(0.01)   # at most 100 status pushes a second

    def broadcast_status(self) -> None:
        for c in list(self.clients.values()):
            self._post(c, self.status_for(c))

    async def _live_loop(self) -> None:
        period = 1.0 / self.live_hz
        next_t = time.monotonic()
        while True:
            next_t += period
            frame = self.controller.live()
            if frame is not None and self.clients:
                self.live_seq += 1
                frame["t"] = "live"
                frame["seq"] = self.live_seq
                data = json.dumps(frame, separators=(",", ":"))   # once, whatever the pages
                for c in list(self.clients.values()):
                    self._post(c, data)
            delay = next_t - time.monotonic()
            if delay < -period:        # fell behind (a stalled loop): do not burst to catch up
                next_t = time.monotonic()
                delay = 0.0
            await asyncio.sleep(max(0.0, delay))

    async def _sender(self, client: Client) -> None:
        while True:
            data = await client.queue.get()
            await client.ws.send_text(data)

    async def _watchdog(self) -> None:
        """A controlling page that stays connected but answers nothing is lost too."""
        tick = 0.01
        last = time.monotonic()
        while True:
            await asyncio.sleep(tick)
            now = time.monotonic()
            late = now - last - tick
            last = now
            if late > 0.05:
                continue       # this loop itself stalled: the page's answers may be unread yet
            cid = self.controller_id
            c = self.clients.get(cid) if cid is not None else None
            if c is not None and self._motors_on() and now - c.last_seen_s > self.client_timeout_s:
                self._lost_controller(c, "the controlling page stopped answering")
                try:
                    await c.ws.close(code=4000, reason="no answer")
                except Exception:  # noqa: BLE001 - already gone
                    pass

    def _motors_on(self) -> bool:
        """Something to stop: a session, or the motors on (a silent page matters only then)."""
        run = self.controller.run
        return self.controller.dev is not None and (
            (run is not None and run.active) or
            self.controller.status.get("state") in ("RUNNING", "ARMED", "HOLD", "HOMING"))

    # -- control -----------------------------------------------------------------------------
    def _lost_controller(self, client: Client, how: str) -> None:
        if self.controller_id != client.id:
            return
        self.controller_id = None
        entry = {"t_ns": time.time_ns(), "how": how, "stopped": False}
        if self._motors_on():
            self.controller.stop(f"interrupted: {how}")
            entry["stopped"] = True
        self.drops.append(entry)
        self.broadcast_status()

    async def websocket(self, ws: WebSocket) -> None:
        await ws.accept()
        client = Client(id=next(self._ids), ws=ws)
        self.clients[client.id] = client
        if self.controller_id is None:
            self.controller_id = client.id
        sender = asyncio.create_task(self._sender(client))
        self._post(client, {"t": "hello", "client": client.id})
        self.broadcast_status()
        try:
            while True:
                text = await ws.receive_text()
                client.last_seen_s = time.monotonic()
                try:
                    msg = json.loads(text)
                except ValueError:
                    continue
                if not isinstance(msg, dict) or msg.get("t") == "ack":
                    continue
                if msg.get("t") == "cmd":
                    args = msg.get("args") if isinstance(msg.get("args"), dict) else {}
                    clicked = args.get("clicked_ms")
                    self.received.append((time.time_ns(), str(msg.get("name")), client.id,
                                          float(clicked) if isinstance(clicked, (int, float)) else None))
                    if msg.get("name") == "estop" and client.id == self.controller_id:
                        self.controller.estop()      # at once, not behind the other tasks
                    asyncio.create_task(self._command(client, msg))
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            sender.cancel()
            self.clients.pop(client.id, None)
            self._lost_controller(client, "the controlling page closed or its connection dropped")
            self.broadcast_status()

    async def _command(self, client: Client, msg: dict[str, Any]) -> None:
        name = str(msg.get("name", ""))
        args = msg.get("args") or {}
        reply: dict[str, Any] = {"t": "reply", "id": msg.get("id"), "name": name}
        handler = self.commands.get(name)
        try:
            if handler is None:
                raise FivebarError(f"unknown command {name!r}")
            if name != "take_control" and client.id != self.controller_id:
                raise FivebarError("read-only: another browser controls the device")
            reply["msg"] = await handler(self, client, args if isinstance(args, dict) else {})
            reply["ok"] = True
        except Exception as exc:  # noqa: BLE001 - every failure goes back to the page, in one line
            reply["ok"] = False
            reply["msg"] = " ".join(str(exc).split()) or type(exc).__name__
        self._post(client, reply)
        self.broadcast_status()


def _finite(o: Any) -> Any:
    """``o`` with every NaN or infinity as None (the page's JSON.parse takes neither)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def _json_value(o: Any) -> Any:
    if hasattr(o, "isoformat"):
        return o.isoformat()
    return str(o)


async def _wait(fut: Any, timeout_s: float = 60.0) -> Any:
    return await asyncio.wait_for(asyncio.wrap_future(fut), timeout_s)


async def _cmd_take_control(hub: Hub, client: Client, args: dict[str, Any]) -> str:
    if hub.controller_id is not None and hub.controller_id != client.id:
        raise FivebarError("another browser controls the device")
    hub.controller_id = client.id
    return "this page controls the device"


async def _cmd_release(hub: Hub, client: Client, args: dict[str, Any]) -> str:
    hub._lost_controller(client, "the controlling page released control")
    return "released: this page is read-only now"


async def _cmd_connect(hub: Hub, client: Client, args: dict[str, Any]) -> str:
    sim = bool(args.get("simulator"))
    port = str(args.get("port") or "").strip() or None
    return await _wait(hub.controller.connect(port=port, simulator=sim), 90.0)


def _simple(method: str) -> Handler:
    async def handler(hub: Hub, client: Client, args: dict[str, Any]) -> str:
        return await _wait(getattr(hub.controller, method)())
    return handler


async def _estop_reply(hub: Hub) -> str:
    """STOP itself went to the controller on receipt (Hub.websocket); this is the page's answer."""
    if hub.controller.dev is None:
        raise FivebarError("no device connected")
    return "STOP sent: motors off, ESTOP latched"


async def _cmd_stop(hub: Hub, client: Client, args: dict[str, Any]) -> str:
    return await _wait(hub.controller.stop("stopped by the therapist"))


async def _cmd_service(hub: Hub, client: Client, args: dict[str, Any], name: str) -> str:
    if hub.services is None:
        raise FivebarError(f"{name}: not available in this console")
    return await hub.services.command(name, hub.controller, args)


COMMANDS: dict[str, Handler] = {
    "take_control": _cmd_take_control,
    "release_control": _cmd_release,
    "connect": _cmd_connect,
    "disconnect": _simple("disconnect"),
    "estop": lambda hub, client, args: _estop_reply(hub),
    "clear_fault": _simple("clear_fault"),
    "zero": _simple("zero"),
    "pause": _simple("pause"),
    "resume": _simple("resume"),
    "stop": _cmd_stop,
}
for _name in ("start", "home", "add_patient"):
    COMMANDS[_name] = (lambda n: (lambda hub, client, args: _cmd_service(hub, client, args, n)))(_name)


class _Guard:
    """ASGI middleware: the token (when set), local Host and Origin (when not), the CSP header."""

    def __init__(self, app: Any, token: str | None) -> None:
        self.app = app
        self.token = token

    def _allowed(self, scope: dict[str, Any]) -> tuple[bool, str | None]:
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        host = headers.get("host", "")
        origin = headers.get("origin")
        if self.token is None:
            hostname = host.rsplit(":", 1)[0] if not host.startswith("[") else host.split("]")[0] + "]"
            if not is_local_host(hostname):
                return False, None
            if origin is not None and origin not in (f"http://{host}",):
                return False, None
            return True, None
        qs = scope.get("query_string", b"").decode("latin-1")
        given = None
        for part in qs.split("&"):
            if part.startswith("token="):
                given = part[6:]
        cookie = headers.get("cookie", "")
        for part in cookie.split(";"):
            k, _, v = part.strip().partition("=")
            if k == TOKEN_COOKIE and given is None:
                given = v
        if origin is not None and origin != f"http://{host}" and origin != f"https://{host}":
            return False, None
        ok = given is not None and hmac.compare_digest(given.encode(), self.token.encode())
        return ok, (given if ok and f"token={given}" in qs else None)

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        ok, set_cookie = self._allowed(scope)
        if not ok:
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 4403})
                return
            resp = PlainTextResponse("forbidden: this console needs its token (open the address it printed)",
                                     status_code=403)
            await resp(scope, receive, send)
            return

        async def send_with_headers(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                headers.append((b"content-security-policy", CSP.encode()))
                headers.append((b"x-content-type-options", b"nosniff"))
                headers.append((b"referrer-policy", b"no-referrer"))
                headers.append((b"cache-control", b"no-store"))
                if set_cookie:
                    headers.append((b"set-cookie", f"{TOKEN_COOKIE}={set_cookie}; HttpOnly; SameSite=Strict; "
                                                   "Path=/".encode()))
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_headers)


def create_app(controller: Controller, *, token: str | None = None, live_hz: float = 30.0,
               client_timeout_s: float = 0.5, services: Any = None) -> Any:
    """The console as an ASGI application around ``controller`` (see the module doc).

    ``services`` (optional) answers the patient/program/session reads and the commands that need
    the therapy records: ``start``, ``home``, ``add_patient`` (see :mod:`.services`)."""
    hub = Hub(controller, live_hz=live_hz, client_timeout_s=client_timeout_s, services=services)

    async def index(request: Request) -> Response:
        return FileResponse(STATIC_DIR / "index.html", media_type="text/html")

    async def status(request: Request) -> Response:
        return JSONResponse(hub.status_for(None))

    async def ports(request: Request) -> Response:
        from serial.tools import list_ports

        return JSONResponse([{"device": p.device, "description": p.description} for p in list_ports.comports()])

    async def api(request: Request) -> Response:
        if services is None:
            return JSONResponse({"error": "no therapy records in this console"}, status_code=404)
        try:
            data = await services.read(request.path_params["what"], dict(request.query_params))
        except FivebarError as exc:
            return JSONResponse({"error": str(exc)}, status_code=400)
        if isinstance(data, Path):
            return FileResponse(data)
        # datetimes (the records' times) as ISO 8601; NaN never reaches the page
        body = json.dumps(_finite(data), default=_json_value, allow_nan=False)
        return Response(body, media_type="application/json")

    routes = [
        Route("/", index),
        Route("/api/status", status),
        Route("/api/ports", ports),
        Route("/api/{what:path}", api),
        WebSocketRoute("/ws", hub.websocket),
        Mount("/static", app=StaticFiles(directory=STATIC_DIR), name="static"),
    ]
    @contextlib.asynccontextmanager
    async def lifespan(app: Any) -> Any:
        await hub.startup()
        try:
            yield
        finally:
            await hub.shutdown()

    app = Starlette(routes=routes, lifespan=lifespan)
    app.state.hub = hub
    guarded = _Guard(app, token)
    guarded.state = app.state  # type: ignore[attr-defined]
    guarded.hub = hub  # type: ignore[attr-defined]
    return guarded
