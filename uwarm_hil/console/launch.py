"""`uwarm-hil run --live`: the console as a process of its own beside the pair (never a
thread of the launcher, never inside a 1 kHz loop), at the launcher's ordinary priority."""

from __future__ import annotations

import select
import subprocess
import sys
import time
from pathlib import Path

from uwarm_common.netns import die_with_parent
from uwarm_hil.launch.processes import terminate

START_TIMEOUT_S = 60.0  # python, aiohttp and the DBC's compilation on a loaded host


class ConsoleNotStarted(RuntimeError):
    """The console refused (a port in use, a bus it cannot open): its one line."""


def start_console(bus_flags: list[str], port: int, stats_out: Path,
                  bus_netns_of: int | None = None) -> tuple[subprocess.Popen[str], str]:
    """The console process and its ``live: URL`` line, once it serves."""
    argv = [sys.executable, "-m", "uwarm_hil.cli", "monitor", *bus_flags, "--port", str(port),
            "--stats-out", str(stats_out)]
    if bus_netns_of is not None:
        argv += ["--bus-netns-of", str(bus_netns_of)]
    # its own process group (a terminal's Ctrl-C reaches the launcher, which stops it last),
    # and it dies with the launcher
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=die_with_parent)
    assert proc.stdout is not None
    deadline = time.monotonic() + START_TIMEOUT_S
    while (left := deadline - time.monotonic()) > 0:
        ready, _, _ = select.select([proc.stdout], [], [], min(left, 0.2))
        if ready:
            line = proc.stdout.readline().strip()
            if line.startswith("live: "):
                return proc, line
            if not line and proc.poll() is not None:
                break
        elif proc.poll() is not None:
            break
    stop_console(proc)
    err = (proc.stderr.read() if proc.stderr else "").strip().splitlines()
    raise ConsoleNotStarted(err[-1] if err else f"the console did not start within "
                            f"{START_TIMEOUT_S:g} s")


def stop_console(proc: subprocess.Popen[str]) -> int | None:
    terminate(proc, 10.0)
    return proc.returncode


def check_port_free(port: int) -> str | None:
    """Why ``--live-port`` cannot be used (one line), before anything starts; None if free."""
    import errno
    import socket

    if port == 0:
        return None
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(("127.0.0.1", port))
        except OSError as exc:
            return (f"127.0.0.1:{port} is in use: give another --live-port, or 0 for a free one"
                    if exc.errno == errno.EADDRINUSE else f"127.0.0.1:{port}: {exc.strerror}")
    return None


def console_line(stats: Path) -> str | None:
    """The console's own figures after the run, for the launcher's last lines."""
    import json

    try:
        s = json.loads(stats.read_text())
    except (OSError, ValueError):
        return None
    drops = s.get("socket_drops")
    return (f"live console: {s.get('frames', 0)} frames, "
            f"{'?' if drops is None else drops} dropped in its socket, "
            f"{100 * s.get('cpu_s', 0) / max(s.get('uptime_s', 1), 1e-3):.1f} % of a core "
            f"({stats})")
