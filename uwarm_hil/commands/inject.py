"""``uwarm-hil inject``: a misbehaving node on the bus, for testing the pair under attack.

Modes: ``babble`` (one ID flooded at a high rate, a babbling idiot), ``unknown`` (bursts of
IDs nobody owns), ``random`` (random IDs and payloads, some on the pair's own IDs),
``corrupt`` (valid-looking frames on the encoder and torque IDs with bad CRCs).  Bounded in
count and time; prints what it sent as JSON.
"""

from __future__ import annotations

import argparse
import json
import random
import time
from collections.abc import Iterator

import can

from uwarm_common.bus import add_bus_arguments
from uwarm_common.cli_support import COUNT, DURATION, number, open_bus_or_exit
from uwarm_common.codec import load_codec
from uwarm_common.timing import now_ns, sleep_until

MODES = ("babble", "unknown", "random", "corrupt")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_bus_arguments(p)
    p.add_argument("mode", choices=MODES)
    p.add_argument("--rate", type=number(0.0, 100_000.0, low_open=True, unit="frames/s"),
                   default=2000.0, help="frames per second (2000)")
    p.add_argument("--count", type=COUNT, default=10000, help="stop after this many (10000)")
    p.add_argument("--duration", type=DURATION, default=30.0, help="stop after this long [s]")
    p.add_argument("--id", type=lambda x: int(x, 0), default=0x050, help="babble ID (0x050)")
    p.add_argument("--seed", type=int, default=1)


def frames(mode: str, babble_id: int, rng: random.Random) -> Iterator[can.Message]:
    codec = load_codec()
    own = sorted(codec.by_id)
    targets = [codec["ENCODER_FEEDBACK"].frame_id, codec["TORQUE_COMMAND"].frame_id]
    while True:
        if mode == "babble":
            fid, data = babble_id, bytes(rng.randrange(256) for _ in range(8))
        elif mode == "unknown":
            fid = rng.choice([i for i in range(0x300, 0x400)])
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
        elif mode == "random":
            fid = rng.choice(own) if rng.random() < 0.5 else rng.randrange(0x800)
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
        else:
            fid = rng.choice(targets)
            data = bytes(rng.randrange(256) for _ in range(8))
        yield can.Message(arbitration_id=fid, data=data, is_extended_id=False)


def main(args: argparse.Namespace) -> int:
    bus = open_bus_or_exit(args)
    rng = random.Random(args.seed)
    period = int(1e9 / args.rate)
    sent = errors = 0
    start = now_ns()
    end = time.monotonic() + args.duration
    try:
        for msg in frames(args.mode, args.id, rng):
            if sent >= args.count or time.monotonic() > end:
                break
            try:
                bus.send(msg)
                sent += 1
            except can.CanError:
                errors += 1
            sleep_until(start + sent * period)
    finally:
        bus.shutdown()
    print(json.dumps({"mode": args.mode, "sent": sent, "send_errors": errors,
                      "seconds": (now_ns() - start) / 1e9}))
    return 0
