"""The kernel's per-socket drop count (SO_MEMINFO), checked against what really arrived."""

from __future__ import annotations

import socket

from uwarm_common.sockets import socket_drops

SENT = 300


def test_drops_are_what_was_sent_and_never_read() -> None:
    """A loopback UDP socket (no multicast, nothing leaves lo) with a tiny buffer: every
    datagram sent is either read or counted as dropped, none twice."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
        rx.bind(("127.0.0.1", 0))
        assert socket_drops(rx) == 0
        for i in range(SENT):
            tx.sendto(i.to_bytes(2, "little") * 50, rx.getsockname())
        rx.setblocking(False)
        received = 0
        while True:
            try:
                rx.recv(200)
            except BlockingIOError:
                break
            received += 1
        drops = socket_drops(rx)
        assert 0 < received < SENT  # the buffer really overflowed
        assert drops == SENT - received
