"""`uwarm-hil monitor --replay`: a log played into the console's model at a speed, paused and
stepped from the page, on the log's own clock; the operator panel refused (no bus)."""

from __future__ import annotations

import time

import aiohttp
import can

from tests.unit.test_console_live import synced, torque
from tests.unit.test_console_server import TOKEN, serving
from uwarm_common.codec import load_codec
from uwarm_hil.console.replay import ReplayClock, Replayer
from uwarm_hil.console.runtime import listen
from uwarm_hil.console.server import TOKEN_HEADER, Console, OwnFigures


def test_the_clock_pauses_steps_and_changes_speed() -> None:
    c = ReplayClock(100.0, 160.0, speed=10.0)
    assert c.now() == 100.0 and c.paused  # not started: the first page starts it
    c.run()
    time.sleep(0.05)
    assert 100.3 < c.now() < 102.0  # ten times the wall's pace
    c.pause()
    at = c.now()
    time.sleep(0.02)
    assert c.now() == at  # paused: the log stands still
    c.step(0.25)
    assert c.now() == at + 0.25 and c.paused
    c.set_speed(1.0)
    c.run()
    time.sleep(0.05)
    assert at + 0.25 < c.now() < at + 0.25 + 0.5
    c.step(1e6)
    assert c.now() == 160.0  # never past the log's end


def frames(n: int, t0: float = 50.0) -> list[can.Message]:
    codec = load_codec()
    return [torque(codec, k, 1.0 + (k == n // 2), 0.0, True, t0 + k * 1e-3) for k in range(n)]


def test_the_replayer_feeds_frames_as_the_clock_reaches_them() -> None:
    fed: list[float] = []
    r = Replayer(frames(400), lambda m: fed.append(m.timestamp), speed=1.0, step_s=0.1)
    r.start()
    try:
        time.sleep(0.05)
        assert fed == [50.0]  # not started: only the frame at the log's start
        r.control("step")
        deadline = time.monotonic() + 5
        while len(fed) < 100 and time.monotonic() < deadline:
            time.sleep(0.005)
        time.sleep(0.05)
        assert len(fed) in (100, 101)  # 50.000 .. 50.100: one step of the log, then paused
        r.control("speed", 100.0)
        r.control("play")
        deadline = time.monotonic() + 5
        while not r.state()["done"] and time.monotonic() < deadline:
            time.sleep(0.005)
        assert r.state()["done"] and fed == sorted(fed) and len(fed) == 400
    finally:
        r.stop()


def test_a_replay_page_gets_the_log_on_its_clock_and_refuses_commands() -> None:
    codec = load_codec()
    model = synced(codec)
    msgs = frames(2000)  # 2 s of torque frames, one spike at 1 s
    replayer = Replayer(msgs, model.feed, speed=20.0, step_s=0.1)
    sock = listen(0)
    console = Console(model, None, OwnFigures(), sock.getsockname()[1], TOKEN, False,
                      replay=replayer)

    async def check(s: aiohttp.ClientSession, base: str) -> None:
        headers = {TOKEN_HEADER: TOKEN, "Origin": base}
        async with s.post(base + "/api/command", json={"command": "estop"},
                          headers=headers) as r:
            assert r.status == 409 and "replay" in (await r.json())["lines"][0]
        async with s.post(base + "/api/replay", json={"action": "rewind"},
                          headers=headers) as r:
            assert r.status == 400
        ws = await s.ws_connect(f"{base.replace('http', 'ws')}/ws?token={TOKEN}",
                                headers={"Origin": base})
        hello = (await ws.receive_json(timeout=10))["hello"]
        assert hello["replay"]["of"] == 2000 and hello["replay"]["length_s"] == 1.999
        top, last_t = 0.0, 0.0
        while True:
            up = await ws.receive_json(timeout=10)
            if up["series"] and up["series"]["tau1"]:
                top = max(top, up["series"]["tau1"][1])
                last_t = up["t"]
            if up["replay"]["done"]:
                break
        await ws.close()
        assert top == 2.0  # the one-frame spike survived, at 20x
        assert 1.5 < last_t <= 1.999  # the page's time axis is the log's

    replayer.start()
    try:
        serving(console, sock, check)
    finally:
        replayer.stop()
