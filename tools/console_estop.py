"""ESTOP through the console's HTTP endpoint against a real-time pair, timed on the bus.

    flock /tmp/uwarm-rt.lock uwarm-hil isolated -- python tools/console_estop.py --clicks 12

Inside an isolated namespace: starts the controller and the plant in real time (SCHED_FIFO,
as `uwarm-hil run` does; limits wide enough that a loaded host does not fault them) and
`uwarm-hil monitor`, and records the bus with a passive node of its own (the frames' kernel
receive times).  Then, ``--clicks`` times: ENABLE, ACTIVE on the bus with the arm driven,
a random 0.2-0.6 s, ESTOP POSTed as the page does (token, Origin, JSON), and from the bus:
when the console's OPERATOR_COMMAND went out and the first TORQUE_COMMAND after it with
enable off and both torques zero; then RESET.  Prints one JSON object: each click's
POST -> ESTOP frame on the bus -> zero torque, and their percentiles.  The page's click
adds the browser's fetch (~1 ms, tests/bus/test_console.py).  A measurement, not a test.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import aiohttp
import can
import numpy as np

from uwarm_common.bus import open_bus
from uwarm_common.codec import load_codec
from uwarm_common.sockets import grow_receive_buffer, socket_of
from uwarm_hil.bus.monitor import LiveMonitor

PY = sys.executable
BUS = ["-i", "udp_multicast"]


class Tape(can.Listener):
    """Every torque frame's (bus time, zero?) and every OPERATOR_COMMAND's bus time."""

    def __init__(self) -> None:
        codec = load_codec()
        self.monitor = LiveMonitor(codec)
        self.op_id = codec["OPERATOR_COMMAND"].frame_id
        self.torques: list[tuple[float, bool]] = []
        self.commands: list[float] = []
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        self.monitor(msg)
        with self.lock:
            if msg.arbitration_id == self.op_id:
                self.commands.append(msg.timestamp)
            elif msg.arbitration_id == self.monitor.streams.torque_id:
                tq = self.monitor.streams.torque
                if tq.counter >= 0:
                    self.torques.append((msg.timestamp, not tq.enable and tq.tau1 == 0.0
                                         and tq.tau2 == 0.0))

    def after(self, t: float) -> tuple[float | None, float | None, bool]:
        """The first ESTOP frame and the first zero-torque frame after ``t``, and whether
        the arm was driven up to ``t``."""
        with self.lock:
            cmd = next((c for c in self.commands if c > t), None)
            driven = any(not z for ts, z in self.torques[-3000:] if t - 0.05 < ts <= t)
            zero = next((ts for ts, z in self.torques if ts > t and z), None)
        return cmd, zero, driven


async def wait_state(tape: Tape, state: str, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while tape.monitor.state != state:
        if time.monotonic() > end:
            raise TimeoutError(f"no {state} on the bus within {timeout:g} s "
                               f"(the controller says {tape.monitor.state})")
        await asyncio.sleep(0.01)


async def clicks(url: str, tape: Tape, n: int) -> list[dict[str, Any]]:
    base, token = url.split("/?token=")
    headers = {"X-Uwarm-Token": token, "Origin": base}
    out: list[dict[str, Any]] = []
    async with aiohttp.ClientSession() as s:

        async def post(command: str) -> dict[str, Any]:
            async with s.post(base + "/api/command", json={"command": command},
                              headers=headers) as r:
                return dict(await r.json())

        await wait_state(tape, "READY", 60)
        tries = 0
        while len(out) < n and tries < 4 * n:
            tries += 1
            if tape.monitor.state != "READY":  # a FAULT the loaded host made: start again
                await post("reset")
                try:
                    await wait_state(tape, "READY", 3.0)
                except TimeoutError:
                    continue
            await post("enable")
            try:
                await wait_state(tape, "ACTIVE", 5.0)
            except TimeoutError:  # refused (feedback not healthy yet): again
                continue
            await asyncio.sleep(random.uniform(0.2, 0.6))
            t0 = time.time()
            verdict = await post("estop")
            t1 = time.time()
            await wait_state(tape, "ESTOP")
            await asyncio.sleep(0.05)
            cmd, zero, driven = tape.after(t0)
            out.append({"post_ms": round((t1 - t0) * 1e3, 2), "driven": driven,
                        "post_to_frame_ms": None if cmd is None else round((cmd - t0) * 1e3, 2),
                        "frame_to_zero_ms": None if cmd is None or zero is None
                        else round((zero - cmd) * 1e3, 2),
                        "post_to_zero_ms": None if zero is None else round((zero - t0) * 1e3, 2),
                        "rc": verdict.get("rc")})
            print(json.dumps(out[-1]), file=sys.stderr, flush=True)
            await post("reset")
            with contextlib.suppress(TimeoutError):
                await wait_state(tape, "READY", 3.0)
    return out


def summary(rows: list[dict[str, Any]], key: str) -> dict[str, float] | None:
    v = np.array([r[key] for r in rows if r[key] is not None and r["driven"]], dtype=float)
    if not len(v):
        return None
    return {"n": len(v), **{f"p{q}": round(float(np.percentile(v, q)), 2)
                            for q in (0, 50, 90, 100)}}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--clicks", type=int, default=12)
    p.add_argument("--out", default=None, help="the run folder (default: a temporary one)")
    p.add_argument("--console-normal", action="store_true",
                   help="the console at normal priority (its --no-realtime): the comparison")
    args = p.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="console-estop-"))
    out.mkdir(parents=True, exist_ok=True)
    bus = open_bus(interface="udp_multicast")
    grow_receive_buffer(socket_of(bus), 8 << 20)
    tape = Tape()
    notifier = can.Notifier(bus, [tape], timeout=0.05)
    common = [*BUS, "--run-dir", str(out)]
    # real time (SCHED_FIFO, as `uwarm-hil run`); wide limits: a loaded host must not fault
    # the pair, the measurement is the ESTOP's path
    ctrl = subprocess.Popen([PY, "-m", "controller.cli", *common, "--feedback-timeout", "200"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    plant = subprocess.Popen([PY, "-m", "plant_emulator.cli", *common, "--watchdog-ms", "500"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    console = subprocess.Popen([PY, "-m", "uwarm_hil.cli", "monitor", *BUS, "--timeout", "2",
                                "--stats-out", str(out / "console.json"),
                                *(["--no-realtime"] if args.console_normal else [])],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert console.stdout is not None
        url = console.stdout.readline().strip().removeprefix("live: ")
        rows = asyncio.run(clicks(url, tape, args.clicks))
    finally:
        for proc in (console, ctrl, plant):
            proc.terminate()
            proc.wait(timeout=20)
        notifier.stop()
        bus.shutdown()
    print(json.dumps({"clicks": rows, "load": os.getloadavg(), **{k: summary(rows, k) for k in (
        "post_to_frame_ms", "frame_to_zero_ms", "post_to_zero_ms", "post_ms")}}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
