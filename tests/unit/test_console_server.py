"""The console's server: nothing without the token, no command from another origin, and a
panel ESTOP is the operator tool's frame on the bus (python-can's virtual bus here)."""

from __future__ import annotations

import asyncio
import subprocess
import sys
from collections.abc import Awaitable, Callable
from typing import Any

import aiohttp
import can
import pytest

from uwarm_common.codec import load_codec
from uwarm_common.law_ids import LAW_WIRE_IDS
from uwarm_common.protocol import OpCommand
from uwarm_hil.console.live import LiveModel
from uwarm_hil.console.panel import Panel
from uwarm_hil.console.runtime import listen
from uwarm_hil.console.server import TOKEN_HEADER, Console, OwnFigures, Reader, serve

CHANNEL = "console-server-test"
TOKEN = "t0ken-for-this-test"


def with_console(test: Callable[[aiohttp.ClientSession, str, can.BusABC], Awaitable[None]]
                 ) -> None:
    """Serve a console on a free port; ``test(session, base_url, listener_bus)``."""
    codec = load_codec()
    bus = can.Bus(interface="virtual", channel=CHANNEL)
    listener = can.Bus(interface="virtual", channel=CHANNEL)
    model = LiveModel(codec)
    panel = Panel(bus, codec, None, lambda: can.Bus(interface="virtual", channel=CHANNEL),
                  lambda: "READY", timeout=0.1)
    sock = listen(0)
    port = sock.getsockname()[1]
    console = Console(model, panel, OwnFigures(bus, Reader(bus, model)), port, TOKEN, False)

    try:
        serving(console, sock, lambda session, base: test(session, base, listener))
    finally:
        bus.shutdown()
        listener.shutdown()


def serving(console: Console, sock: Any,
            test: Callable[[aiohttp.ClientSession, str], Awaitable[None]]) -> None:
    """``test(session, base_url)`` against ``console`` served on ``sock``."""
    port = sock.getsockname()[1]

    async def main() -> None:
        stop = asyncio.Event()
        server = asyncio.create_task(serve(console, sock, stop))
        try:
            async with aiohttp.ClientSession() as session:
                base = f"http://127.0.0.1:{port}"
                for _ in range(200):  # the site is up once it answers
                    try:
                        async with session.get(base + "/"):
                            break
                    except aiohttp.ClientConnectionError:
                        await asyncio.sleep(0.01)
                await test(session, base)
        finally:
            stop.set()
            await server

    asyncio.run(main())


def operator_frames(listener: can.BusABC) -> list[int]:
    """The OPERATOR_COMMAND commands waiting on the listener's queue."""
    op = load_codec()["OPERATOR_COMMAND"]
    out, values = [], [0.0] * len(op.signal_names)
    while (m := listener.recv(0.05)) is not None:
        if m.arbitration_id == op.frame_id and op.decode(m.data, values) == 0:
            out.append(int(values[op.index("OpCmd_Command")]))
    return out


def test_the_page_needs_the_token() -> None:
    async def check(s: aiohttp.ClientSession, base: str, _bus: can.BusABC) -> None:
        for url in (base + "/", base + "/?token=wrong"):
            async with s.get(url) as r:
                assert r.status == 403
                assert "token" in await r.text()
        async with s.get(f"{base}/?token={TOKEN}") as r:
            assert r.status == 200
            page = await r.text()
            assert "uPlot" in page and "/*UPLOT_JS*/" not in page  # the vendored library
            assert "frame-ancestors 'none'" in r.headers["Content-Security-Policy"]
            assert "http" not in page.split("<script")[1].split(">")[0]  # nothing from a CDN

    with_console(check)


def test_the_websocket_needs_the_token_and_our_origin() -> None:
    async def check(s: aiohttp.ClientSession, base: str, _bus: can.BusABC) -> None:
        ws_base = base.replace("http://", "ws://")
        for url, headers in ((ws_base + "/ws", {}),
                             (f"{ws_base}/ws?token={TOKEN}", {"Origin": "http://evil.example"})):
            with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                await s.ws_connect(url, headers=headers)
            assert refused.value.status == 403
        ws = await s.ws_connect(f"{ws_base}/ws?token={TOKEN}", headers={"Origin": base})
        hello = await ws.receive_json(timeout=10)
        update = await ws.receive_json(timeout=10)
        await ws.close()
        assert hello["hello"]["laws"] == list(LAW_WIRE_IDS)  # the page's SELECT-LAW list
        assert hello["hello"]["key_configured"] is False and hello["hello"]["replay"] is None
        assert {"series", "status", "rates", "rejected", "own"} <= set(update)

    with_console(check)


def test_a_command_needs_token_same_origin_and_json() -> None:
    async def check(s: aiohttp.ClientSession, base: str, bus: can.BusABC) -> None:
        good = {TOKEN_HEADER: TOKEN, "Origin": base}
        refused: list[tuple[dict[str, str], Any, str]] = [
            ({"Origin": base}, {"command": "estop"}, "token"),
            ({TOKEN_HEADER: TOKEN, "Origin": "http://evil.example"}, {"command": "estop"},
             "cross-origin"),
            ({TOKEN_HEADER: TOKEN, "Origin": "null"}, {"command": "estop"}, "cross-origin"),
            ({TOKEN_HEADER: TOKEN}, {"command": "estop"}, "Origin"),
            ({**good, "Host": "evil.example:80"}, {"command": "estop"}, "Host"),
        ]
        for headers, body, why in refused:
            async with s.post(base + "/api/command", json=body, headers=headers) as r:
                assert r.status == 403, headers
                assert why in (await r.json())["lines"][0]
        # a cross-site form post: text/plain needs no preflight, so it must be refused here
        async with s.post(base + "/api/command", data='{"command": "estop"}',
                          headers={**good, "Content-Type": "text/plain"}) as r:
            assert r.status == 403
        assert operator_frames(bus) == []  # nothing refused reached the bus
        async with s.post(base + "/api/command", json={"command": "fly"}, headers=good) as r:
            assert r.status == 400 and "unknown command" in (await r.json())["lines"][0]
        async with s.post(base + "/api/command", json={"command": "estop"}, headers=good) as r:
            assert r.status == 200
            result = await r.json()
        assert result["command"] == "ESTOP" and result["rc"] == 0
        assert result["lines"][0] == "sent estop"
        assert operator_frames(bus) == [OpCommand.ESTOP]
        # any other command: `uwarm-hil operator`'s own code, on a bus of its own
        async with s.post(base + "/api/command", json={"command": "disable"}, headers=good) as r:
            result = await r.json()
        assert result["lines"][:2] == [
            "sent disable", "DISABLE: no CONTROLLER_STATUS within 0.1 s: not confirmed (is a "
            "controller on this bus?)"]
        assert operator_frames(bus) == [OpCommand.DISABLE]

    with_console(check)


def test_a_port_in_use_is_one_line_and_exit_2() -> None:
    taken = listen(0)
    try:
        port = taken.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "monitor", "-i", "virtual",
                            "--port", str(port)], capture_output=True, text=True, timeout=120)
    finally:
        taken.close()
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"127.0.0.1:{port}" in lines[0] and "in use" in lines[0]
    assert r.stdout == ""


def test_run_live_runs_the_console_outside_the_namespace() -> None:
    """The inner launcher gets the run's arguments without --live (the outer one serves)."""
    from uwarm_hil.launch.live_console import without_live

    assert without_live(["--duration", "3", "--live", "--live-port", "8080", "--lockstep",
                         "--live-port=9", "--quiet"]) == ["--duration", "3", "--lockstep",
                                                          "--quiet"]
