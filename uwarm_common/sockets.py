"""What the kernel knows about a bus's socket: its receive buffer and the frames it dropped
because that buffer was full (SO_MEMINFO's drop count: the same for a SocketCAN and a UDP
socket).  A frame the kernel drops never reaches the node, so no protocol check can count
it; this does, so a node's summary says when its socket overflowed instead of leaving a
silent gap.
"""

from __future__ import annotations

import socket
import struct

import can

SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)
SO_MEMINFO = getattr(socket, "SO_MEMINFO", 55)  # Linux >= 4.12; Python does not name it
SK_MEMINFO_VARS, SK_MEMINFO_DROPS = 9, 8  # linux/sock_diag.h


def socket_of(bus: can.BusABC) -> socket.socket | None:
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)  # udp_multicast
    if sock is None:
        sock = getattr(bus, "socket", None)  # socketcan
    return sock if isinstance(sock, socket.socket) else None


def socket_drops(sock: socket.socket) -> int | None:
    """Frames the kernel dropped on this socket since it was opened (None: cannot tell)."""
    try:
        info = sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 4 * SK_MEMINFO_VARS)
    except OSError:
        return None
    return int(struct.unpack(f"{SK_MEMINFO_VARS}I", info)[SK_MEMINFO_DROPS])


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
    """Frames the kernel dropped on this bus's socket since construction; None where the
    interface has no socket (virtual) or the kernel cannot tell."""

    def __init__(self, bus: can.BusABC) -> None:
        self._socket = socket_of(bus)
        self._start = self.total()

    def total(self) -> int | None:
        return socket_drops(self._socket) if self._socket is not None else None

    def since_start(self) -> int | None:
        now = self.total()
        return now - self._start if now is not None and self._start is not None else None
