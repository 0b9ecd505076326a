"""``uwarm-hil bustest``: two processes exchange frames on a bus; counters checked, losses
counted, round-trip latency measured.

The initiator sends TORQUE_COMMAND frames; the responder answers each with an
ENCODER_FEEDBACK frame.  Both check every frame's CRC and alive counter.  One-way latency is
half the round trip (both ends on one machine, no clock offset to trust).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from typing import Any

import numpy as np

from uwarm_common.bus import add_bus_arguments, bus_flags, config_from_namespace, open_bus
from uwarm_common.cli_support import COUNT, check_bus_or_exit, number
from uwarm_common.codec import Receiver, Status, Transmitter, load_codec
from uwarm_common.timing import now_ns, percentiles


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_bus_arguments(p)
    p.add_argument("--count", type=COUNT, default=10000, help="frames each way (10000)")
    p.add_argument("--timeout-ms", type=number(0.0, 10_000.0, low_open=True, unit="ms"),
                   default=50.0, help="reply timeout")


READY = "ready"  # the responder's first line: its bus is open


def main(args: argparse.Namespace) -> int:
    check_bus_or_exit(args)  # refused here, not in the two children
    flags = bus_flags(config_from_namespace(args))
    responder = subprocess.Popen([sys.executable, "-m", "uwarm_hil.commands.bustest", "respond",
                                  "--count", str(args.count), "--timeout-ms",
                                  str(args.timeout_ms), *flags], stdout=subprocess.PIPE,
                                 text=True)
    assert responder.stdout is not None
    if responder.stdout.readline().strip() != READY:  # it is on the bus: start sending
        print("error: the responder did not come up", file=sys.stderr)
        responder.kill()
        return 1
    initiator = subprocess.run([sys.executable, "-m", "uwarm_hil.commands.bustest", "initiate",
                                "--count", str(args.count), "--timeout-ms",
                                str(args.timeout_ms), *flags], stdout=subprocess.PIPE, text=True)
    out_r, _ = responder.communicate(timeout=60 + 2 * args.timeout_ms / 1e3)
    result = {"initiator": json.loads(initiator.stdout or "{}"),
              "responder": json.loads(out_r or "{}")}
    print(json.dumps(result, indent=2))
    return 0 if initiator.returncode == 0 and responder.returncode == 0 else 1


def initiate(count: int, timeout_s: float, bus_cfg: dict[str, Any]) -> dict[str, Any]:
    codec = load_codec()
    bus = open_bus(bus_cfg)
    tx = Transmitter(codec["TORQUE_COMMAND"])
    rx = Receiver(codec["ENCODER_FEEDBACK"], None)
    import can

    msg = can.Message(arbitration_id=tx.codec.frame_id, is_extended_id=False,
                      data=bytearray(8))
    rtt = np.full(count, np.nan)
    timeouts = 0
    i_j1 = tx.codec.index("TorqueCmd_Joint1")
    try:
        for k in range(count):
            tx.values[i_j1] = (k % 1000) * 0.01
            msg.data[:] = tx.pack()
            t0 = now_ns()
            bus.send(msg)
            deadline = t0 + int(timeout_s * 1e9)
            while True:
                left = (deadline - now_ns()) / 1e9
                reply = bus.recv(max(0.0, left)) if left > 0 else None
                if reply is None:
                    timeouts += 1
                    break
                if reply.arbitration_id == rx.codec.frame_id and rx.accept(reply.data) == 0:
                    rtt[k] = (now_ns() - t0) / 1e3
                    break
    finally:
        bus.shutdown()
    return {"sent": count, "replies": int(np.isfinite(rtt).sum()), "timeouts": timeouts,
            "lost_by_counter": rx.lost,
            "rejected": {Status(i).name: n for i, n in enumerate(rx.rejected) if i and n},
            "one_way_latency_us": percentiles(rtt / 2.0)}


def respond(count: int, timeout_s: float, bus_cfg: dict[str, Any]) -> dict[str, Any]:
    import can

    codec = load_codec()
    bus = open_bus(bus_cfg)
    rx = Receiver(codec["TORQUE_COMMAND"], None)
    tx = Transmitter(codec["ENCODER_FEEDBACK"])
    msg = can.Message(arbitration_id=tx.codec.frame_id, is_extended_id=False,
                      data=bytearray(8))
    received = 0
    print(READY, flush=True)
    idle_since = time.monotonic()
    try:
        # the initiator starts after READY (seconds under an emulator); then an idle spell
        # longer than its reply timeout (5 s at least) ends it
        idle_limit = max(5.0, 2.0 * timeout_s)
        while received < count and \
                time.monotonic() - idle_since < (idle_limit if received else 120.0):
            frame = bus.recv(0.5)
            if frame is None or frame.arbitration_id != rx.codec.frame_id:
                continue
            idle_since = time.monotonic()
            if rx.accept(frame.data) != Status.OK:
                continue
            received += 1
            msg.data[:] = tx.pack()
            bus.send(msg)
    finally:
        bus.shutdown()
    return {"received": received, "lost_by_counter": rx.lost,
            "rejected": {Status(i).name: n for i, n in enumerate(rx.rejected) if i and n}}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m uwarm_hil.commands.bustest")
    parser.add_argument("role", choices=("initiate", "respond"))
    parser.add_argument("--count", type=int, default=10000)
    parser.add_argument("--timeout-ms", type=float, default=50.0)
    add_bus_arguments(parser)
    a = parser.parse_args()
    cfg = config_from_namespace(a)
    res = initiate(a.count, a.timeout_ms / 1e3, cfg) if a.role == "initiate" \
        else respond(a.count, a.timeout_ms / 1e3, cfg)
    print(json.dumps(res))
