"""python-can's udp_multicast datagrams read and written without its per-frame Python.

A python-can ``UdpMulticastBus`` sends each frame as a msgpack map in one fixed key order
(``can.interfaces.udp_multicast.utils.pack_message``).  Its receive path costs a ``select``,
the msgpack unpack, a ``Message(check=True)`` and ``BusABC.recv``'s loop for every frame,
about half of a controller cycle's read here; its send path a dict and a msgpack pack.

``UdpWire`` reads the socket itself (``recvmsg_into``, ``MSG_DONTWAIT``) and takes the common
shape apart with byte compares at known offsets: a standard-ID data frame, no channel, each
field in python-can's order.  Any other datagram (an extended ID, a channel, a remote or
error frame, a sender with another layout, garbage) goes to python-can's own
``unpack_message(check=True)``, so what a node sees is exactly what python-can would hand it,
including what it refuses (counted as undecodable, as ``TolerantUdpMulticastBus`` does).
``sender`` turns a preallocated message into a function that sends its current data as the
datagram python-can's ``pack_message`` makes (checked byte for byte at build time).

Only for a bus without user-space filters and with kernel timestamps (``SO_TIMESTAMPNS``);
``UdpWire.of`` says None otherwise, and the caller keeps python-can's path.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from collections.abc import Callable
from typing import Any

import can
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from uwarm_common.bus import TolerantUdpMulticastBus

MAX_DATAGRAM = 4096  # python-can's max_buffer: a longer datagram is cut as python-can cuts it
SO_TIMESTAMPNS = 35  # linux (python-can's constant)
_TIMESPEC = struct.Struct("@ll")
_ANC_SIZE = socket.CMSG_SPACE(_TIMESPEC.size)
DONTWAIT = getattr(socket, "MSG_DONTWAIT", 0x40)
PEEK = socket.MSG_PEEK

# the fixed pieces of pack_message's map, in its key order
_HEAD = b"\x8b\xa9timestamp\xcb"  # map of 11, "timestamp", float64 (8 bytes follow)
_ARB = b"\xaearbitration_id"  # at byte 20
_FLAGS = (b"\xaeis_extended_id\xc2\xafis_remote_frame\xc2\xaeis_error_frame\xc2"
          b"\xa7channel\xc0\xa3dlc")  # standard ID, data frame, channel None
_DATA = b"\xa4data\xc4"  # "data", bin 8 (its length byte follows)
_TF = {False: b"\xc2", True: b"\xc3"}
# tail after the data -> (is_fd, bitrate_switch, error_state_indicator); python-can refuses
# the switch and the indicator on a classic frame, so those tails stay python-can's to judge
_TAILS = {b"\xa5is_fd" + _TF[fd] + b"\xaebitrate_switch" + _TF[brs]
          + b"\xb5error_state_indicator" + _TF[esi]: (fd, brs, esi)
          for fd in (False, True) for brs in (False, True) for esi in (False, True)
          if fd or not (brs or esi)}
_TAIL_LEN = len(next(iter(_TAILS)))


class UdpWire:
    def __init__(self, bus: Any) -> None:
        mc = bus._multicast
        self.bus = bus
        self.sock: socket.socket = mc._socket
        self.destination = mc._send_destination
        self.fd = bus.protocol == can.CanProtocol.CAN_FD
        self.buffer = bytearray(MAX_DATAGRAM)
        self._view = memoryview(self.buffer)
        self._peek = bytearray(MAX_DATAGRAM)  # the rehearsal's: never the frames' buffer
        self.fast = 0  # datagrams taken apart here
        self.slow = 0  # datagrams handed to python-can's unpack

    @classmethod
    def of(cls, bus: can.BusABC) -> UdpWire | None:
        """The fast path for this bus, or None (not a tolerant udp_multicast bus as python-can
        4.x builds it, user-space filters set, or no kernel timestamps)."""
        if not isinstance(bus, TolerantUdpMulticastBus) or bus.filters:
            return None
        mc = getattr(bus, "_multicast", None)
        if mc is None or not getattr(mc, "timestamp_nanosecond", False) \
                or not isinstance(getattr(mc, "_socket", None), socket.socket) \
                or getattr(mc, "max_buffer", None) != MAX_DATAGRAM \
                or not hasattr(mc, "_send_destination"):
            return None
        return cls(bus)

    # ------------------------------------------------------------------ receive
    def recv(self, timeout: float) -> can.Message | None:
        """The next frame, as python-can's ``bus.recv(timeout)`` would return it."""
        end = 0.0
        while True:
            msg, got = self._read_one()
            if msg is not None:
                return msg
            if got:
                continue  # a datagram python-can would not hand over: the next one
            if timeout <= 0.0:
                return None
            now = time.monotonic()
            if not end:
                end = now + timeout
            elif now >= end:
                return None
            if not select.select([self.sock], [], [], end - now)[0]:
                return None

    def rehearse(self) -> None:
        """The receive path once without taking anything: the next datagram is peeked (left
        queued) and parsed into a frame that is dropped (the runner's rehearsal)."""
        try:
            n, _, _, _ = self.sock.recvmsg_into((self._peek,), _ANC_SIZE, DONTWAIT | PEEK)
        except OSError:
            return
        parse(self._peek, n, 0.0)

    def _read_one(self) -> tuple[can.Message | None, bool]:
        """(frame or None, whether a datagram was read)."""
        try:
            n, anc, _, _ = self.sock.recvmsg_into((self.buffer,), _ANC_SIZE, DONTWAIT)
        except BlockingIOError:
            return None, False
        except OSError as exc:
            raise can.CanOperationError(f"Failed to receive from IP/UDP socket: {exc}") from exc
        if len(anc) != 1:
            raise can.CanOperationError(
                "Only requested a single extra field but got a different amount")
        level, kind, cmsg = anc[0]
        if level != socket.SOL_SOCKET or kind != SO_TIMESTAMPNS:
            raise can.CanOperationError("received control message type that was not requested")
        seconds, nanoseconds = _TIMESPEC.unpack(cmsg)
        if nanoseconds >= 1e9:
            raise can.CanOperationError(
                f"Timestamp nanoseconds field was out of range: {nanoseconds} not less than 1e9")
        timestamp = seconds + nanoseconds * 1.0e-9
        msg = parse(self.buffer, n, timestamp)
        if msg is None:
            self.slow += 1
            try:
                msg = unpack_message(bytes(self._view[:n]), replace={"timestamp": timestamp},
                                     check=True)
            except Exception:  # noqa: BLE001 - as TolerantUdpMulticastBus: counted, skipped
                self.bus.undecodable += 1
                return None, True
        else:
            self.fast += 1
        if msg.is_fd and not self.fd:
            return None, True  # python-can drops CAN FD frames on a classic bus
        return msg, True

    # ------------------------------------------------------------------ send
    def sender(self, msg: can.Message) -> Callable[[], None] | None:
        """A function that sends ``msg`` with its data as it is at the call, as python-can's
        ``bus.send(msg)`` would; None when this message is not of the common shape (its
        other fields must not change after this)."""
        if msg.is_fd and not self.fd:
            return None
        length = len(msg.data)
        saved = bytes(msg.data)
        try:
            wire = []
            for fill in (0x00, 0xA5):
                msg.data[:] = bytes([fill]) * length
                wire.append(pack_message(msg))
        finally:
            msg.data[:] = saved
        for fill, packed in zip((0x00, 0xA5), wire, strict=True):
            read = parse(bytearray(packed), len(packed), 0.0)
            if read is None or read.data != bytes([fill]) * length:
                return None
        head = wire[0][:len(wire[0]) - _TAIL_LEN - length]
        tail = wire[0][len(wire[0]) - _TAIL_LEN:]
        sendto, destination, data = self.sock.sendto, self.destination, msg.data

        def send() -> None:
            datagram = head + data + tail
            if len(datagram) != len(head) + length + _TAIL_LEN:
                raise ValueError(f"frame 0x{msg.arbitration_id:x}: data length changed from "
                                 f"{length} to {len(data)}")
            try:
                sent = sendto(datagram, destination)
            except OSError as exc:
                raise can.CanOperationError("failed to send via socket") from exc
            if sent < len(datagram):
                raise can.CanTimeoutError()
        return send


def parse(b: bytearray, n: int, timestamp: float) -> can.Message | None:
    """The frame in ``b[:n]`` if it has python-can's common shape, else None.  Every index
    read is below ``n`` once the last length check holds (the buffer may hold older bytes
    past ``n``)."""
    if n < 40 or not b.startswith(_HEAD) or not b.startswith(_ARB, 20):
        return None
    first = b[35]
    if first < 0x80:
        fid, pos = first, 36
    elif first == 0xCC:
        fid, pos = b[36], 37
    elif first == 0xCD:
        fid, pos = (b[36] << 8) | b[37], 38
        if fid >= 0x800:
            return None  # python-can's to refuse
    else:
        return None
    if not b.startswith(_FLAGS, pos, n):
        return None
    pos += len(_FLAGS)
    start = pos + 1 + len(_DATA) + 1  # the dlc, "data", the data's length
    if start > n:
        return None
    dlc = b[pos]
    if dlc >= 0x80 or not b.startswith(_DATA, pos + 1, n) or b[start - 1] != dlc:
        return None
    end = start + dlc
    if end + _TAIL_LEN != n:
        return None
    flags = _TAILS.get(bytes(b[end:n]))
    if flags is None or dlc > (64 if flags[0] else 8):
        return None
    msg = can.Message.__new__(can.Message)
    msg.timestamp = timestamp
    msg.arbitration_id = fid
    msg.is_extended_id = msg.is_remote_frame = msg.is_error_frame = False
    msg.channel = None
    msg.dlc = dlc
    msg.data = b[start:end]
    msg.is_fd, msg.bitrate_switch, msg.error_state_indicator = flags
    msg.is_rx = True
    return msg
