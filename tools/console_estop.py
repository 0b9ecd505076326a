"""ESTOP through the console's HTTP endpoint during a real-time run, timed on the bus.

    flock /tmp/uwarm-rt.lock .venv/bin/python tools/console_estop.py --after 3 -- --duration 30

Starts `uwarm-hil run --live ARGS` (the console outside the run's namespace, as a user's
browser sees it), waits for ACTIVE on its websocket and ``--after`` seconds more, POSTs
ESTOP as the page does (token, Origin, JSON), and reads the run's bus.log: the first TORQUE_COMMAND
after the POST with enable off and both torques zero (none: the arm was not driven just
before it).  Prints the POST's round trip and
the POST -> zero-torque time (the page's click adds the browser's fetch, ~1 ms).  The run
then ends on ESTOP (exit 1: an ESTOP is not a complete run).  A measurement, not a test.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import aiohttp


async def post_estop(url: str, after: float) -> tuple[float, float, dict]:
    """ESTOP ``after`` seconds into ACTIVE (as the console's websocket reports it)."""
    base, token = url.split("/?token=")
    async with aiohttp.ClientSession() as s:
        ws = await s.ws_connect(f"{base.replace('http', 'ws')}/ws?token={token}",
                                headers={"Origin": base})
        async for msg in ws:
            if json.loads(msg.data).get("status", {}).get("state") == "ACTIVE":
                break
        await ws.close()
        await asyncio.sleep(after)
        t0 = time.time()
        async with s.post(base + "/api/command", json={"command": "estop"},
                          headers={"X-Uwarm-Token": token, "Origin": base}) as r:
            body = await r.json()
        return t0, time.time(), body


def first_zero_after(log: Path, t: float) -> float | None:
    from uwarm_common.codec import load_codec
    from uwarm_common.observer import StreamObserver
    from uwarm_hil.buslog import messages_in_stamp_order

    obs = StreamObserver(load_codec())
    enabled = False  # the arm was driven up to the ESTOP: the time means something
    for msg in messages_in_stamp_order(log):
        if obs.accept(msg) == "torque":
            tq = obs.torque
            if msg.timestamp <= t:
                enabled = tq.enable
            elif not tq.enable and tq.tau1 == 0.0 and tq.tau2 == 0.0:
                return float(msg.timestamp) if enabled else None
    return None


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--after", type=float, default=3.0, help="seconds of ACTIVE before ESTOP")
    p.add_argument("--out", default="runs/console-estop")
    p.add_argument("run_args", nargs=argparse.REMAINDER)
    args = p.parse_args()
    out = Path(args.out)
    run = subprocess.Popen([sys.executable, "-m", "uwarm_hil.cli", "run", "--live", "--quiet",
                            "--no-report", "--out", str(out),
                            *[a for a in args.run_args if a != "--"]],
                           stderr=subprocess.PIPE, text=True)
    assert run.stderr is not None
    url = None
    for line in run.stderr:
        if m := re.match(r"live: (\S+)", line):
            url = m.group(1)
            break
    if url is None:
        print("no live: line", file=sys.stderr)
        return 1
    t0, t1, body = asyncio.run(post_estop(url, args.after))
    rest = run.stderr.read()
    code = run.wait()
    zero = first_zero_after(out / "bus.log", t0)
    sent = body.get("sent_at")  # when the console's ESTOP frame went out (its clock: ours)
    print(json.dumps({"run_exit": code, "verdict": body, "post_round_trip_ms": (t1 - t0) * 1e3,
                      "post_to_zero_torque_ms": None if zero is None else (zero - t0) * 1e3,
                      "post_to_frame_sent_ms": None if sent is None else (sent - t0) * 1e3,
                      "frame_sent_to_zero_torque_ms": None if zero is None or sent is None
                      else (zero - sent) * 1e3,
                      "run_tail": rest.strip().splitlines()[-3:]}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
