"""What the kernel knows about a bus's socket: its receive buffer and the datagrams it
dropped because that buffer was full (udp_multicast: ``/proc/net/udp*`` column 'drops').
A frame the kernel drops never reaches the node, so no protocol check can count it; this
does, so a node's summary says when its socket overflowed instead of leaving a silent gap.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import can

SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)


def socket_of(bus: can.BusABC) -> socket.socket | None:
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)  # udp_multicast
    if sock is None:
        sock = getattr(bus, "socket", None)  # socketcan
    return sock if isinstance(sock, socket.socket) else None


def udp_drops(inode: int) -> int | None:
    """The kernel's drop count for the UDP socket with this inode."""
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) >= 13 and fields[9] == str(inode):
                return int(fields[12])
    return None


def grow_receive_buffer(sock: socket.socket | None, nbytes: int) -> int | None:
    """Ask for ``nbytes`` of receive buffer (FORCE needs CAP_NET_ADMIN; the kernel caps the
    plain request at net.core.rmem_max); returns what the socket got."""
    if sock is None:
        return None
    for opt in (SO_RCVBUFFORCE, socket.SO_RCVBUF):
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, nbytes)
            break
        except OSError:
            continue
    return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))


class KernelDrops:
    """Datagrams the kernel dropped on this bus's socket since construction; None where the
    interface cannot tell (socketcan, virtual)."""

    def __init__(self, bus: can.BusABC) -> None:
        sock = socket_of(bus)
        self._inode = os.fstat(sock.fileno()).st_ino if sock is not None else None
        self._start = self.total()

    def total(self) -> int | None:
        return udp_drops(self._inode) if self._inode is not None else None

    def since_start(self) -> int | None:
        now = self.total()
        return now - self._start if now is not None and self._start is not None else None
