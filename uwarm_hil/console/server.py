"""The console's web server (aiohttp): one page, one websocket, one command endpoint.

Bound to 127.0.0.1 only.  Nothing is served without the random token of this run (the page
and the websocket take it in the query, a command in the ``X-Uwarm-Token`` header).  A
command must also be same-origin: its ``Origin`` is this server's, its ``Host`` is this
server's (no DNS rebinding), and it is JSON (a cross-site form cannot send that without a
CORS preflight, which is never answered), so no other page in the browser can move the arm.
The page and the chart library are in the package (``static/``): it works offline.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import secrets
import socket
import time
from importlib import resources
from typing import Any

import can
from aiohttp import WSMsgType, web

from uwarm_common.law_ids import LAW_WIRE_IDS
from uwarm_common.protocol import OpCommand
from uwarm_common.sockets import KernelDrops
from uwarm_hil.console.live import LiveModel
from uwarm_hil.console.panel import CommandError, Panel
from uwarm_hil.console.replay import SPEEDS, Replayer
from uwarm_hil.console.worker import Worker

UPDATE_HZ = 30.0
TOKEN_HEADER = "X-Uwarm-Token"
REFUSED_TOKEN = ("this console needs its token: open the exact address `uwarm-hil monitor` "
                 "printed (http://127.0.0.1:PORT/?token=...)")


def new_token() -> str:
    return secrets.token_urlsafe(18)


def _static(name: str) -> str:
    return resources.files("uwarm_hil.console").joinpath("static", name).read_text("utf-8")


def page(nonce: str) -> str:
    """The one page, with the vendored uPlot inlined (one request, all behind the token)."""
    return (_static("index.html").replace("/*UPLOT_CSS*/", _static("uPlot.min.css"))
            .replace("/*UPLOT_JS*/", _static("uPlot.iife.min.js"))
            .replace("__NONCE__", nonce))


class Reader(Worker):
    """The bus in a thread of its own: every frame to the model, errors counted."""

    name = "console-reader"

    def __init__(self, bus: can.BusABC, model: LiveModel) -> None:
        self.bus, self.model = bus, model
        self.recv_errors = 0
        self.first_error = ""
        super().__init__()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(0.05)
            except Exception as exc:  # an undecodable datagram, a bus error: count, go on
                self.recv_errors += 1
                self.first_error = self.first_error or f"{type(exc).__name__}: {exc}"
                continue
            if msg is not None:
                self.model.feed(msg)


class OwnFigures:
    """The console's own cost and losses: its socket's kernel drops, its CPU share (a replay:
    no bus, no reader; its CPU share only)."""

    def __init__(self, bus: can.BusABC | None = None, reader: Reader | None = None) -> None:
        self.drops = KernelDrops(bus) if bus is not None else None
        self.reader = reader
        self.t0 = time.monotonic()
        self._mark = (self.t0, time.process_time())
        self.cpu_share = 0.0

    def sample(self) -> dict[str, Any]:
        now, cpu = time.monotonic(), time.process_time()
        if now - self._mark[0] >= 1.0:
            self.cpu_share = (cpu - self._mark[1]) / (now - self._mark[0])
            self._mark = (now, cpu)
        return {"socket_drops": self.drops.since_start() if self.drops else None,
                "recv_errors": self.reader.recv_errors if self.reader else 0,
                "cpu_share": round(self.cpu_share, 4), "uptime_s": round(now - self.t0, 1),
                "cpu_s": round(cpu, 3)}


class Console:
    def __init__(self, model: LiveModel, panel: Panel | None, figures: Any, port: int,
                 token: str, key_configured: bool, replay: Replayer | None = None) -> None:
        """``panel`` None: a replay (``replay``), no bus to command."""
        self.model, self.panel, self.figures, self.replay = model, panel, figures, replay
        self.token, self.port, self.key_configured = token, port, key_configured
        self.hosts = {f"127.0.0.1:{port}", f"localhost:{port}"}
        self.origins = {f"http://{h}" for h in self.hosts}
        self.clients: set[web.WebSocketResponse] = set()
        self.updates = 0

    # ------------------------------------------------------------------ checks
    def _token_ok(self, given: str | None) -> bool:
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    def _refusal(self, request: web.Request, token: str | None, command: bool) -> str | None:
        """Why ``request`` is refused, or None."""
        if request.host not in self.hosts:
            return f"Host {request.host!r} is not this console's (127.0.0.1:{self.port})"
        if not self._token_ok(token):
            return REFUSED_TOKEN
        origin = request.headers.get("Origin")
        if command and origin is None:
            return "a command needs the Origin header of this console's page"
        if origin is not None and origin not in self.origins:
            return f"cross-origin request from {origin!r} refused"
        if command and request.content_type != "application/json":
            return "a command is a JSON POST (Content-Type: application/json)"
        return None

    # ------------------------------------------------------------------ routes
    async def index(self, request: web.Request) -> web.StreamResponse:
        why = self._refusal(request, request.query.get("token"), command=False)
        if why:
            return web.Response(status=403, text=f"403 forbidden: {why}\n")
        nonce = secrets.token_urlsafe(12)
        return web.Response(text=page(nonce), content_type="text/html", headers={
            "Content-Security-Policy": (
                f"default-src 'none'; script-src 'nonce-{nonce}'; style-src 'unsafe-inline'; "
                f"connect-src 'self' ws://127.0.0.1:{self.port} ws://localhost:{self.port}; "
                "img-src data:; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"),
            "X-Frame-Options": "DENY", "Referrer-Policy": "no-referrer",
            "Cache-Control": "no-store", "X-Content-Type-Options": "nosniff"})

    async def websocket(self, request: web.Request) -> web.StreamResponse:
        why = self._refusal(request, request.query.get("token"), command=False)
        if why:
            return web.Response(status=403, text=f"403 forbidden: {why}\n")
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)
        await ws.send_str(json.dumps({"hello": {
            "key_configured": self.key_configured, "update_hz": UPDATE_HZ,
            "laws": list(LAW_WIRE_IDS), "speeds": SPEEDS,
            "replay": self.replay.state() if self.replay else None}}))
        self.clients.add(ws)
        if self.replay is not None and not self.replay.clock.started:
            self.replay.clock.run()  # from the first page on: it sees the log's start
        try:
            async for msg in ws:  # the page sends nothing; this waits for its close
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self.clients.discard(ws)
        return ws

    async def command(self, request: web.Request) -> web.StreamResponse:
        why = self._refusal(request, request.headers.get(TOKEN_HEADER), command=True)
        if why:
            return web.json_response({"rc": None, "lines": [f"refused: {why}"]}, status=403)
        if self.panel is None:
            return web.json_response({"rc": None, "lines": [
                "refused: a replay: no bus to command (the panel acts on a running rig)"]},
                status=409)
        try:
            body = await request.json()
            if not isinstance(body, dict):
                raise CommandError("the body must be a JSON object")
            command, law = self.panel.parse(body)
        except (ValueError, CommandError) as exc:
            return web.json_response({"rc": None, "lines": [f"refused: {exc}"]}, status=400)
        # ESTOP leaves now, from this handler; its verdict (and any other command) is
        # waited for in a worker thread
        sent_at = self.panel.send_estop() if command == OpCommand.ESTOP else None
        result = await asyncio.get_running_loop().run_in_executor(
            None, self.panel.run, command, law, sent_at)
        return web.json_response(result)

    async def replay_control(self, request: web.Request) -> web.StreamResponse:
        """The page's replay buttons (same checks as a command)."""
        why = self._refusal(request, request.headers.get(TOKEN_HEADER), command=True)
        if why:
            return web.json_response({"error": f"refused: {why}"}, status=403)
        if self.replay is None:
            return web.json_response({"error": "not a replay"}, status=409)
        try:
            body = await request.json()
            if not isinstance(body, dict):
                raise ValueError("the body must be a JSON object")
            speed = body.get("speed")
            self.replay.control(str(body.get("action")),
                                None if speed is None else float(speed))
        except (ValueError, TypeError) as exc:
            return web.json_response({"error": f"refused: {exc}"}, status=400)
        return web.json_response(self.replay.state())

    # ------------------------------------------------------------------ the updates
    async def push(self, stop: asyncio.Event) -> None:
        period = 1.0 / UPDATE_HZ
        replay = self.replay
        t0 = replay.clock.start if replay else time.monotonic()
        last = None
        while not stop.is_set():
            wall = time.monotonic()
            now = replay.clock.now() if replay else wall  # the model runs on the log's clock
            update = self.model.tick(now)
            if now == last:
                update["series"] = None  # a paused replay: no new point (the page skips it)
            last = now
            update["t"] = round(now - t0, 4)
            update["own"] = self.figures.sample()
            update["commands"] = self.panel.history[-8:] if self.panel else []
            update["replay"] = replay.state() if replay else None
            data = json.dumps(update)
            self.updates += 1
            for ws in list(self.clients):
                with contextlib.suppress(ConnectionError, RuntimeError):
                    await ws.send_str(data)
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), max(0.0, period - (time.monotonic() - wall)))

    def app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/", self.index)
        # nothing, but no 404 in the browser's console (it asks even for the refusal page)
        app.router.add_get("/favicon.ico", _no_content)
        app.router.add_get("/ws", self.websocket)
        app.router.add_post("/api/command", self.command)
        app.router.add_post("/api/replay", self.replay_control)
        return app


async def _no_content(_request: web.Request) -> web.Response:
    return web.Response(status=204)


async def serve(console: Console, sock: socket.socket, stop: asyncio.Event) -> None:
    runner = web.AppRunner(console.app(), access_log=None, handle_signals=False,
                           shutdown_timeout=1.0)
    await runner.setup()
    await web.SockSite(runner, sock).start()
    pusher = asyncio.create_task(console.push(stop))
    try:
        await stop.wait()
    finally:
        await pusher
        for ws in list(console.clients):
            with contextlib.suppress(Exception):
                await ws.close()
        await runner.cleanup()
