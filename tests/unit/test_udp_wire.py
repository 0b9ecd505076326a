"""The udp_multicast fast path against python-can's own pack and unpack.

``udp_wire.parse`` must hand over exactly what ``unpack_message(check=True)`` makes of a
datagram, or decline it (None: python-can's path then judges it), for every message python-can
can send and for any bytes at all; ``UdpWire.sender`` must put python-can's exact datagram on
the wire.
"""

from __future__ import annotations

from typing import Any

import can
import pytest
from can.interfaces.udp_multicast.utils import pack_message, unpack_message
from hypothesis import given
from hypothesis import strategies as st

from uwarm_common.port import message_for
from uwarm_common.udp_wire import UdpWire, parse

FIELDS = ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame",
          "channel", "dlc", "data", "is_fd", "is_rx", "bitrate_switch", "error_state_indicator")
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def fields(msg: can.Message) -> dict[str, Any]:
    return {f: getattr(msg, f) for f in FIELDS}


def python_can(datagram: bytes, timestamp: float) -> can.Message | None:
    """What python-can's udp_multicast receive makes of a datagram (None: it raises)."""
    try:
        return unpack_message(datagram, replace={"timestamp": timestamp}, check=True)
    except Exception:  # noqa: BLE001 - any refusal
        return None


def fast(datagram: bytes, timestamp: float, stale: bytes = b"") -> can.Message | None:
    """``parse`` on the datagram in a receive buffer that holds older bytes past it."""
    buf = bytearray(datagram + stale)
    return parse(buf, len(datagram), timestamp)


@st.composite
def messages(draw: st.DrawFn) -> can.Message:
    """Any message python-can accepts (check=True), the common shape most often."""
    fd = draw(st.booleans())
    extended = draw(st.sampled_from([False, False, False, True]))
    remote = not fd and draw(st.sampled_from([False] * 5 + [True]))
    error = not remote and draw(st.sampled_from([False] * 5 + [True]))
    length = draw(st.sampled_from(FD_LENGTHS if fd else range(9)))
    return can.Message(
        timestamp=draw(st.floats(0, 2e9)),
        arbitration_id=draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF)),
        is_extended_id=extended, is_remote_frame=remote, is_error_frame=error,
        channel=draw(st.sampled_from([None, None, None, "vcan0", 3])),
        dlc=0 if remote else length,
        data=b"" if remote else draw(st.binary(min_size=length, max_size=length)),
        is_fd=fd, bitrate_switch=fd and draw(st.booleans()),
        error_state_indicator=fd and draw(st.booleans()), check=True)


@given(msg=messages(), ts=st.floats(0, 2e9), stale=st.binary(max_size=80))
def test_a_sent_message_is_read_as_python_can_reads_it(msg: can.Message, ts: float,
                                                       stale: bytes) -> None:
    datagram = pack_message(msg)
    ref = python_can(datagram, ts)
    assert ref is not None
    got = fast(datagram, ts, stale)
    common = not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame) \
        and msg.channel is None
    if common:
        assert got is not None  # the fast path takes every frame of the nodes' own shape
    if got is not None:
        assert fields(got) == fields(ref)
        assert type(got.data) is bytearray


@given(msg=messages(), at=st.integers(0, 200), value=st.integers(0, 255),
       cut=st.integers(0, 200), ts=st.floats(0, 2e9))
def test_any_damaged_datagram_is_read_as_python_can_reads_it_or_left_to_it(
        msg: can.Message, at: int, value: int, cut: int, ts: float) -> None:
    datagram = bytearray(pack_message(msg))
    if at < len(datagram):
        datagram[at] = value
    datagram = datagram[:max(1, len(datagram) - cut % 4)] if cut % 5 == 0 else datagram
    got = fast(bytes(datagram), ts, b"\xc3" * 64)
    if got is not None:
        ref = python_can(bytes(datagram), ts)
        assert ref is not None and fields(got) == fields(ref)


@given(junk=st.binary(max_size=300), ts=st.floats(0, 2e9))
def test_random_bytes_are_never_read_differently(junk: bytes, ts: float) -> None:
    got = fast(junk, ts)
    if got is not None:
        ref = python_can(junk, ts)
        assert ref is not None and fields(got) == fields(ref)


def test_python_can_refusals_stay_python_cans() -> None:
    """DLC and length disagree; an 11-bit ID of 0x800; a classic frame with bit-rate switch:
    python-can refuses each, and so the fast path must not take them."""
    good = pack_message(message_for(0x101, 8))
    assert fast(good, 1.0) is not None
    dlc = good.replace(b"\xa3dlc\x08", b"\xa3dlc\x07")
    wide = good.replace(b"\xcd\x01\x01", b"\xcd\x08\x00")
    brs = good.replace(b"\xaebitrate_switch\xc2", b"\xaebitrate_switch\xc3")
    for bad in (dlc, wide, brs):
        assert bad != good and python_can(bad, 1.0) is None and fast(bad, 1.0) is None


class FakeSocket:
    def __init__(self) -> None:
        self.sent: list[tuple[bytes, Any]] = []

    def sendto(self, data: bytes, destination: Any) -> int:
        self.sent.append((bytes(data), destination))
        return len(data)


class FakeBus:
    """What UdpWire reads of a python-can UdpMulticastBus."""

    def __init__(self, fd: bool = True) -> None:
        self.protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20
        self._multicast = type("mc", (), {"_socket": FakeSocket(),
                                          "_send_destination": ("239.74.163.2", 43113)})()
        self.undecodable = 0


@given(fid=st.integers(0, 0x7FF), fd=st.booleans(), data=st.data())
def test_the_sender_puts_python_cans_exact_datagram_on_the_wire(fid: int, fd: bool,
                                                               data: st.DataObject) -> None:
    length = data.draw(st.sampled_from(FD_LENGTHS if fd else range(9)))
    msg = message_for(fid, length, fd)
    bus = FakeBus()
    send = UdpWire(bus).sender(msg)
    assert send is not None
    for _ in range(3):  # the data as it is at each call
        msg.data[:] = data.draw(st.binary(min_size=length, max_size=length))
        send()
        sent, destination = bus._multicast._socket.sent[-1]
        assert sent == pack_message(msg) and destination == ("239.74.163.2", 43113)


def test_the_sender_declines_what_it_cannot_template_and_refuses_a_changed_length() -> None:
    wire = UdpWire(FakeBus(fd=False))
    assert wire.sender(message_for(0x101, 16, fd=True)) is None  # python-can refuses it
    ext = can.Message(arbitration_id=0x1234567, is_extended_id=True, data=bytearray(8))
    assert wire.sender(ext) is None  # not the common shape: python-can's send
    msg = message_for(0x101, 8)
    send = wire.sender(msg)
    assert send is not None
    msg.data.append(0)
    with pytest.raises(ValueError, match="data length changed"):
        send()


ROUND_TRIP = """
import json, socket, time
import can
from can.interfaces.udp_multicast.utils import pack_message
from uwarm_common.bus import open_bus
from uwarm_common.netns import prepare_loopback
from uwarm_common.port import BusPort, message_for
prepare_loopback()
a, b = BusPort(open_bus({"interface": "udp_multicast"})), open_bus({"interface": "udp_multicast"})
filtered = open_bus({"interface": "udp_multicast"}, can_filters=[{"can_id": 1, "can_mask": 0x7FF}])
out = {"fast_path": a.wire is not None, "filtered_fast_path": BusPort(filtered).wire is not None}
msg = message_for(0x101, 8)
send = BusPort(b).sender(msg)
ext = can.Message(arbitration_id=0x1234567, data=b"ext")
raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
for k in range(3):
    msg.data[:] = bytes([k]) * 8
    send()
raw.sendto(b"not msgpack", ("239.74.163.2", 43113))
b.send(ext)
got = []
t0 = time.monotonic()
while len(got) < 4 and time.monotonic() - t0 < 5:
    m = a.recv(0.5)
    if m is not None:
        got.append([m.arbitration_id, m.is_extended_id, bytes(m.data).hex(), m.timestamp > 0])
out["got"] = got
out["undecodable"] = a.receive_errors
out["empty"] = a.recv(0.0) is None
t0 = time.monotonic(); a.recv(0.05); out["waited"] = time.monotonic() - t0 >= 0.04
out["fast"], out["slow"] = a.wire.fast, a.wire.slow
for bus in (a.bus, b, filtered):
    bus.shutdown()
print(json.dumps(out))
"""


def test_round_trip_on_the_isolated_bus(isolated) -> None:
    """Fast send and receive on a real socket: frames in order, python-can's path for an
    extended ID, a non-python-can datagram counted (not raised), timeouts honoured; a bus
    with user-space filters keeps python-can's path (its filters apply there)."""
    import json
    import sys

    r = isolated([sys.executable, "-c", ROUND_TRIP], timeout=60)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["fast_path"] and not out["filtered_fast_path"]
    assert out["got"] == [[0x101, False, f"{k:02x}" * 8, True] for k in range(3)] \
        + [[0x1234567, True, b"ext".hex(), True]]
    assert out["undecodable"] == 1 and out["empty"] and out["waited"]
    assert (out["fast"], out["slow"]) == (3, 2)
