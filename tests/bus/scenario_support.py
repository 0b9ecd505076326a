"""What the bus scenarios share (each runs as a script inside an isolated namespace)."""

from __future__ import annotations

import signal
import socket
import subprocess
from typing import Any

import can


def roomy_receive_buffer(bus: can.BusABC) -> None:
    """The logger must not lose frames when this machine is loaded: a 8 MB socket buffer."""
    sock = bus._multicast._socket  # type: ignore[attr-defined]
    for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if opt is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, 8 << 20)
            return
        except OSError:
            continue


def stop_processes(*procs: subprocess.Popen[Any]) -> None:
    """In order: SIGTERM each node still running and wait for it (20 s, then SIGKILL)."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
