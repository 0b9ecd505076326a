"""Kernel receive filters for python-can's udp_multicast bus (the isolated bus), by CAN ID.

SocketCAN filters by ID in the kernel; python-can's udp_multicast bus filters in Python, after
decoding every datagram (about 14 us of CPU a frame here).  A reader that wants two IDs of a
lockstep pair's thousands of frames a second then spends its time on the others, falls
behind, and sees its answers late (pyxcp timed out so on CONNECT's followers: 0.8 s between
an answer on the bus and pyxcp's next command).  ``filter_ids`` attaches a classic BPF
program to the bus's UDP socket: a datagram is queued only if it carries one of the IDs.

python-can packs each frame as the same msgpack map (``can.interfaces.udp_multicast.utils
.pack_message``): ``timestamp`` (a float64) first, then ``arbitration_id``.  The program
reads the ID at its offset when the datagram has that layout, and lets through any datagram
that has not (python-can's own filter still judges it): a layout python-can might change
costs speed, never a frame.  (A datagram shorter than the first byte read is dropped: no
python-can frame is, and python-can could not decode it.)  The kernel counts a filtered
datagram as dropped on the socket (SO_MEMINFO): ``sockets.socket_drops`` of a filtered bus
is not a loss count.
"""

from __future__ import annotations

import ctypes
import socket
import struct
from collections.abc import Iterable

import can

from uwarm_common.sockets import socket_of

SO_ATTACH_FILTER = getattr(socket, "SO_ATTACH_FILTER", 26)
UDP_HEADER = 8  # a UDP socket's filter sees the datagram from its UDP header on
MAP_11 = 0x8B  # msgpack fixmap of 11 entries
ID_KEY = b"\xaearbitration_id"
ID_KEY_AT = 1 + 10 + 9  # the map byte, "timestamp" (fixstr), its float64
ID_AT = ID_KEY_AT + len(ID_KEY)
UINT16 = 0xCD  # msgpack uint16: IDs 0x100..0x7FF are packed so
# classic BPF opcodes (linux/filter.h)
LD_B_ABS, LD_H_ABS, LD_W_ABS = 0x30, 0x28, 0x20
JEQ_K, RET_K = 0x15, 0x06
ACCEPT, REJECT = 0xFFFF_FFFF, 0


def id_program(ids: Iterable[int]) -> list[tuple[int, int, int, int]]:
    """The BPF program (code, jt, jf, k): accept the datagrams of ``ids`` and any of another
    layout, reject the rest.  IDs 0x100..0x7FF (standard IDs packed as uint16)."""
    wanted = sorted(set(ids))
    if not wanted or not all(0x100 <= i <= 0x7FF for i in wanted):
        raise ValueError(f"IDs 0x100..0x7FF expected, got {[hex(i) for i in wanted]}")
    n = len(wanted)
    reject, accept = 7 + n, 8 + n  # the two RETs, last; a jump from i goes to i + 1 + off

    def to(target: int, i: int) -> int:
        return target - i - 1

    prog = [(LD_B_ABS, 0, 0, UDP_HEADER),
            (JEQ_K, 0, to(accept, 1), MAP_11),  # not python-can's map: accept
            (LD_W_ABS, 0, 0, UDP_HEADER + ID_KEY_AT),
            (JEQ_K, 0, to(accept, 3), int.from_bytes(ID_KEY[:4], "big")),  # other key order
            (LD_B_ABS, 0, 0, UDP_HEADER + ID_AT),
            (JEQ_K, 0, to(reject, 5), UINT16),  # an ID of another size: not one of ours
            (LD_H_ABS, 0, 0, UDP_HEADER + ID_AT + 1)]
    prog += [(JEQ_K, to(accept, 7 + k), 0, frame_id) for k, frame_id in enumerate(wanted)]
    prog += [(RET_K, 0, 0, REJECT), (RET_K, 0, 0, ACCEPT)]
    return prog


def filter_ids(bus: can.BusABC, ids: Iterable[int]) -> bool:
    """Only ``ids`` (and datagrams of an unknown layout) reach ``bus``'s socket from now on.
    False where it cannot be done (not a udp_multicast bus, no Linux socket filters): the
    bus then filters in Python as before."""
    sock = socket_of(bus)
    if sock is None or sock.family not in (socket.AF_INET, socket.AF_INET6) or \
            sock.type != socket.SOCK_DGRAM:
        return False
    prog = id_program(ids)
    code = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *i) for i in prog))
    fprog = struct.pack("HL", len(prog), ctypes.addressof(code))
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, fprog)  # the kernel copies it
    except OSError:
        return False
    return True
