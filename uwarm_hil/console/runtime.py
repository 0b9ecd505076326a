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
import ctypes
import errno
import json
import os
import signal
import socket
import sys
import time
from pathlib import Path
from typing import Any

from uwarm_common.bus import add_bus_arguments, config_from_namespace
from uwarm_common.cli_support import (
    NODE_DURATION,
    add_key_file_argument,
    add_version,
    number,
    open_bus_or_exit,
)

HELP = "browser console for a running rig: live plots and the operator panel"
CLONE_NEWNET = 0x40000000
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}
# below the controller (80), the plant (70) and the run's bus recorder (60): the console can
# never delay them, and the host's normal load cannot delay an ESTOP request in it
CONSOLE_PRIORITY = 50
SWITCH_INTERVAL_S = 0.0005  # the GIL: the server's thread waits <= this for the reader's


def add_parser(sub: argparse._SubParsersAction) -> None:
    from uwarm_common.secoc import KEY_ENV

    p = sub.add_parser("monitor", help=HELP, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_version(p)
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
    p.set_defaults(func=main)


def listen(port: int) -> socket.socket:
    """The listening socket, or one line and exit 2."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(("127.0.0.1", port))
    except OSError as exc:
        sock.close()
        why = ("in use (another console or server?): give another --port, or 0 for a free one"
               if exc.errno == errno.EADDRINUSE else exc.strerror or str(exc))
        print(f"uwarm-hil monitor: error: 127.0.0.1:{port}: {why}", file=sys.stderr)
        raise SystemExit(2) from None
    sock.listen(16)
    sock.setblocking(False)
    return sock


def enter_bus_netns(pid: int, timeout: float = 10.0) -> None:
    """This thread (and threads started after) into ``pid``'s network namespace: sockets
    made before stay where they were made.  Waits for ``pid`` to have left ours (the run's
    unshare does so just after it starts)."""
    path = f"/proc/{pid}/ns/net"
    ours = os.stat("/proc/self/ns/net").st_ino
    deadline = time.monotonic() + timeout
    while True:
        try:
            if os.stat(path).st_ino != ours:
                break
        except FileNotFoundError:
            print(f"uwarm-hil monitor: error: process {pid} is gone: no bus to join",
                  file=sys.stderr)
            raise SystemExit(2) from None
        if time.monotonic() > deadline:
            print(f"uwarm-hil monitor: error: process {pid} has no network namespace of its "
                  f"own after {timeout:g} s", file=sys.stderr)
            raise SystemExit(2)
        time.sleep(0.01)
    libc = ctypes.CDLL(None, use_errno=True)
    fd = os.open(path, os.O_RDONLY)
    try:
        if libc.setns(fd, CLONE_NEWNET) != 0:
            err = ctypes.get_errno()
            print(f"uwarm-hil monitor: error: cannot join the bus's network namespace "
                  f"({os.strerror(err)}; needs root)", file=sys.stderr)
            raise SystemExit(2)
    finally:
        os.close(fd)


def raise_priority(enabled: bool) -> str:
    """Every thread of this process at SCHED_FIFO CONSOLE_PRIORITY (threads started later
    inherit it): the ESTOP request's path is the server's thread, and the reader's thread
    holds the GIL it needs, so both are raised (a normal-priority GIL holder preempted by the
    host's load would stall the server behind it).  What is in force, for the stats."""
    import gc

    sys.setswitchinterval(SWITCH_INTERVAL_S)
    if not enabled:
        return "normal (--no-realtime)"
    gc.collect()
    gc.freeze()  # the set-up's objects: the collector's passes stay short
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(CONSOLE_PRIORITY))
        return f"SCHED_FIFO {CONSOLE_PRIORITY}"
    except (OSError, AttributeError) as exc:
        return f"normal (SCHED_FIFO refused: {getattr(exc, 'strerror', exc)})"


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
            _write_stats(Path(args.stats_out), model, console,
                         {**own, "scheduling": scheduling}, rcvbuf)
    return EXIT_SIGNAL.get(signal.Signals(received[0]), 1) if received else 0


def serve_until_stopped(console: Any, sock: socket.socket, duration: float,
                        received: list[int]) -> None:
    """Serve until --duration or a signal (its number into ``received``)."""
    import asyncio

    from uwarm_hil.console.server import serve

    async def run() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()

        def on_signal(signum: int) -> None:
            received.append(signum)
            stop.set()

        for s in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(s, on_signal, s)
        if duration:
            loop.call_later(duration, stop.set)
        await serve(console, sock, stop)

    asyncio.run(run())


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


def _write_stats(path: Path, model: Any, console: Any, own: dict[str, Any],
                 rcvbuf: int | None) -> None:
    stats = {"frames": model.frames, "counts": {f"0x{k:03X}": v for k, v in
                                                sorted(model.counts.items())},
             "rejected": model.rejected_by_reason(), "updates": console.updates,
             "receive_buffer_bytes": rcvbuf, "commands": console.panel.history, **own}
    path.write_text(json.dumps(stats, indent=1))
