"""The console process: its listening socket, joining the run's bus namespace, its real-time
priority, serving until stopped, and its own figures after the run."""

from __future__ import annotations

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

CLONE_NEWNET = 0x40000000
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}
# below the controller (80), the plant (70) and the run's bus recorder (60): the console can
# never delay them, and the host's normal load cannot delay an ESTOP request in it
CONSOLE_PRIORITY = 50
SWITCH_INTERVAL_S = 0.0005  # the GIL: the server's thread waits <= this for the reader's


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


def write_stats(path: Path, model: Any, console: Any, own: dict[str, Any],
                 rcvbuf: int | None) -> None:
    stats = {"frames": model.frames, "counts": {f"0x{k:03X}": v for k, v in
                                                sorted(model.counts.items())},
             "rejected": model.rejected_by_reason(), "updates": console.updates,
             "receive_buffer_bytes": rcvbuf, "commands": console.panel.history, **own}
    path.write_text(json.dumps(stats, indent=1))
