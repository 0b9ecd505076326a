"""``uwarm-hil monitor -i INTERFACE -c CHANNEL``: a browser console for a running rig.

Listens on the bus as a passive node, in a process of its own, and serves one page on
127.0.0.1 (a random free port, or --port) behind a random token; prints one line,
``live: http://127.0.0.1:PORT/?token=...``, and runs until Ctrl-C, SIGTERM or --duration.
The page plots the joints against the reference, the error, the torques, s and kfuzz, the
controller's state and missed cycles, the torque frames' spacing on the bus; it shows the
fault reason, the plant's watchdog and e-stop, message rates, bus load, frames rejected by
reason and this monitor's own socket drops.  Its operator panel sends ENABLE, DISABLE,
ESTOP, RESET, SELECT-LAW and the trajectory commands through `uwarm-hil operator`'s code,
with --key-file / $UWARM_KEY_FILE when set (the key stays in this process); ESTOP is one
click and never needs a key.  The console runs at SCHED_FIFO 50 when it may (below both
nodes and the run's recorder; --no-realtime: normal priority): on a loaded host an ESTOP
request reached zero torque on the bus in 1.8-20 ms so, in 8.7-46 ms at normal priority.  Exit 0 at
--duration, 130/143 on SIGINT/SIGTERM, 2 for bad input (a port in use, a bus that cannot
open: one line).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from uwarm_common.bus import add_bus_arguments, config_from_namespace
from uwarm_common.cli_support import (
    NODE_DURATION,
    add_key_file_argument,
    number,
    open_bus_or_exit,
)
from uwarm_hil.console.runtime import (
    CONSOLE_PRIORITY,
    EXIT_SIGNAL,
    enter_bus_netns,
    listen,
    raise_priority,
    serve_until_stopped,
    write_stats,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from uwarm_common.secoc import KEY_ENV

    add_bus_arguments(p)
    p.add_argument("--port", type=number(0, 65535, integer=True), default=0,
                   help="TCP port on 127.0.0.1 (default 0: a free one)")
    add_key_file_argument(p, default=os.environ.get(KEY_ENV))
    p.add_argument("--duration", type=NODE_DURATION, default=0.0,
                   help="stop after this many seconds (0: until stopped)")
    p.add_argument("--timeout", type=number(0.05, 30.0, unit="s"), default=1.0,
                   help="seconds a panel command waits for the node's verdict (1)")
    p.add_argument("--replay", metavar="BUS_LOG",
                   help="play a recorded bus (a run's bus.log, any python-can log) into the "
                        "page instead of listening: no bus opened, no operator panel")
    p.add_argument("--speed", type=number(0.01, 1000.0), default=None,
                   help="with --replay: times the log's own pace (1; the page can change it)")
    p.add_argument("--step", type=number(0.001, 60.0, unit="s"), default=None,
                   help="with --replay: seconds of the log one click on the page's step plays "
                        "(0.1)")
    p.add_argument("--no-realtime", action="store_true",
                   help=f"normal priority (default: SCHED_FIFO {CONSOLE_PRIORITY} when allowed, "
                        "below the nodes)")
    p.add_argument("--stats-out", metavar="FILE",
                   help="write this monitor's own figures (frames, socket drops, CPU) as "
                        "JSON here when it stops")
    # `uwarm-hil run --live` on the isolated bus: the server stays in the caller's network
    # namespace (the user's browser reaches it), the bus is read in the run's
    p.add_argument("--bus-netns-of", type=int, metavar="PID", help=argparse.SUPPRESS)


def main(args: argparse.Namespace) -> int:
    from uwarm_common.cli_support import open_checked_bus
    from uwarm_common.codec import load_codec
    from uwarm_common.secoc import KeyFileError, load_key
    from uwarm_common.sockets import grow_receive_buffer, socket_of
    from uwarm_hil.console.live import LiveModel
    from uwarm_hil.console.panel import Panel
    from uwarm_hil.console.server import Console, OwnFigures, Reader, new_token

    if args.replay is None and (args.speed is not None or args.step is not None):
        print("uwarm-hil monitor: error: --speed and --step go with --replay BUS_LOG",
              file=sys.stderr)
        return 2
    if args.replay is not None:
        return replay_main(args)
    try:
        key = load_key(args.key_file) if args.key_file else None
    except KeyFileError as exc:
        print(f"uwarm-hil monitor: {exc}", file=sys.stderr)
        return 2
    sock = listen(args.port)  # before the namespace: the browser's side
    port = sock.getsockname()[1]
    if args.bus_netns_of:
        enter_bus_netns(args.bus_netns_of)
    codec = load_codec()  # compiled before the bus opens: no backlog meanwhile
    model = LiveModel(codec, bitrate=int(getattr(args, "bitrate", None) or 1_000_000))
    bus = open_bus_or_exit(args)
    rcvbuf = grow_receive_buffer(socket_of(bus), 4 << 20)  # ~20 s of the pair's frames
    scheduling = raise_priority(not args.no_realtime)  # before any thread starts
    reader = Reader(bus, model)
    figures = OwnFigures(bus, reader)
    reader.start()
    bus_cfg = config_from_namespace(args)
    panel = Panel(bus, codec, key, lambda: open_checked_bus(bus_cfg),
                  lambda: str(model.status.get("state", "-")), timeout=args.timeout)
    token = new_token()
    console = Console(model, panel, figures, port, token, key is not None)
    received: list[int] = []
    print(f"live: http://127.0.0.1:{port}/?token={token}", flush=True)
    try:
        serve_until_stopped(console, sock, args.duration, received)
    finally:
        reader.stop()
        own = figures.sample()
        bus.shutdown()
        if args.stats_out:
            write_stats(Path(args.stats_out), model, console,
                         {**own, "scheduling": scheduling}, rcvbuf)
    return EXIT_SIGNAL.get(signal.Signals(received[0]), 1) if received else 0


def replay_main(args: argparse.Namespace) -> int:
    """--replay: the log's frames into the page at --speed; no bus, no panel."""
    from uwarm_common.codec import load_codec
    from uwarm_hil.bus.buslog import messages_in_stamp_order
    from uwarm_hil.console.live import LiveModel
    from uwarm_hil.console.replay import Replayer
    from uwarm_hil.console.server import Console, OwnFigures, new_token

    log = Path(args.replay)
    try:
        messages = messages_in_stamp_order(log)
    except (OSError, ValueError) as exc:  # none there, unreadable, a format python-can lacks
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        print(f"uwarm-hil monitor: error: --replay {log}: {why}", file=sys.stderr)
        return 2
    if not messages:
        print(f"uwarm-hil monitor: error: --replay {log}: no frames in it", file=sys.stderr)
        return 2
    sock = listen(args.port)
    model = LiveModel(load_codec())
    replayer = Replayer(messages, model.feed, args.speed or 1.0, args.step or 0.1)
    token = new_token()
    console = Console(model, None, OwnFigures(), sock.getsockname()[1], token, False,
                      replay=replayer)
    received: list[int] = []
    replayer.start()
    print(f"live: http://127.0.0.1:{console.port}/?token={token}  (replay of {log}, "
          f"{len(messages)} frames, {messages[-1].timestamp - messages[0].timestamp:.1f} s)",
          flush=True)
    try:
        serve_until_stopped(console, sock, args.duration, received)
    finally:
        replayer.stop()
    return EXIT_SIGNAL.get(signal.Signals(received[0]), 1) if received else 0
