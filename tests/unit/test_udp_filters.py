"""The isolated bus's kernel ID filter, run here by a small classic-BPF interpreter over the
datagrams python-can really sends (tests/bus/test_udp_filter_bus.py runs it in the kernel)."""

from __future__ import annotations

import struct

import can
import pytest
from can.interfaces.udp_multicast.utils import pack_message

from uwarm_common.udp_filters import id_program

UDP_HEADER = bytes(8)


def run_bpf(prog: list[tuple[int, int, int, int]], packet: bytes) -> int:
    """linux/filter.h semantics for the opcodes used: LD B/H/W ABS, JEQ K, RET K.  A load
    past the packet's end returns 0 (the kernel's rule)."""
    acc, pc = 0, 0
    while True:
        code, jt, jf, k = prog[pc]
        if code in (0x30, 0x28, 0x20):
            size = {0x30: 1, 0x28: 2, 0x20: 4}[code]
            if k + size > len(packet):
                return 0
            acc = int.from_bytes(packet[k:k + size], "big")
        elif code == 0x15:
            pc += jt if acc == k else jf
        elif code == 0x06:
            return k
        else:
            raise AssertionError(f"opcode 0x{code:02X} not expected")
        pc += 1


def passes(prog: list[tuple[int, int, int, int]], payload: bytes) -> bool:
    return run_bpf(prog, UDP_HEADER + payload) != 0


def frame(fid: int, extended: bool = False, **kw: object) -> bytes:
    return pack_message(can.Message(arbitration_id=fid, is_extended_id=extended,
                                    data=b"\x01\x02", **kw))  # type: ignore[arg-type]


def test_only_the_wanted_ids_pass() -> None:
    prog = id_program([0x7E1, 0x300])
    for fid in (0x7E1, 0x300):
        assert passes(prog, frame(fid))
        assert passes(prog, frame(fid, timestamp=1797820256.86))
    for fid in (0x7E0, 0x100, 0x7FF, 0x301, 0x10, 0xFF):  # 0x10, 0xFF: other int sizes
        assert not passes(prog, frame(fid)), hex(fid)
    assert not passes(prog, frame(0x1FFFF7E1, extended=True))  # uint32: not one of ours


def test_a_datagram_of_another_layout_passes_for_python_can_to_judge() -> None:
    """Never a frame lost to the filter: what it cannot read, python-can reads."""
    prog = id_program([0x7E1])
    assert passes(prog, b"hello")  # not msgpack: python-can counts it undecodable
    assert not passes(prog, b"")  # too short to read: the kernel drops it (nothing to decode)
    assert passes(prog, frame(0x7E0, timestamp=0))  # an int timestamp: the ID sits elsewhere
    other_order = b"\x8b" + struct.pack(">B", 0xA4) + b"data" + bytes(40)
    assert passes(prog, other_order)


def test_ids_the_program_cannot_match_are_refused() -> None:
    for bad in ([], [0xFF], [0x800]):
        with pytest.raises(ValueError):
            id_program(bad)
