"""Secured CAN FD profile of the cyclic frames (dbc/uwarm_fd_secoc.dbc), SecOC style.

Bytes 0..7 are the classic frame (E2E CRC, alive counter, signals), then ``*_Freshness`` (32
bits, sent in full) and ``*_MAC`` = the first 4 bytes of AES-128-CMAC(key, data ID | bytes
1..11).  The receiver checks the E2E layer, then that the freshness is newer than the last
accepted one (serial-number order, RFC 1982: REPLAYED otherwise, STALE if equal), then the MAC
(BAD_MAC), then the alive counter for lost frames (COUNTER_JUMP above ``max_delta``).  A
recorded frame never verifies again, and a node without the key cannot make one (2^-32 per
try).

Two freshness sources:
* ``clock_us`` given (both ends): the freshness is the sender's clock in microseconds (mod
  2^32) and the receiver also refuses a frame more than ``window_us`` (1 s) from its own clock
  - so a frame recorded more than ~1 s earlier is refused even by a receiver that has just
  started.  Needs clocks agreeing within the window (one host: CLOCK_REALTIME; separate ECUs:
  PTP/NTP).
* otherwise a counter (+1 per frame, random start): no clock needed, but a receiver that
  starts while an attacker replays trusts the first authentic frame it sees.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from uwarm_common.codec import Codec, DbcError, MessageCodec, Status
from uwarm_common.secoc import MAC_BYTES

FV_MOD = 1 << 32
HALF = 1 << 31


def _secured_layout(codec: MessageCodec) -> tuple[int, int, int]:
    prefix = codec.signal_names[codec.counter_index].rsplit("_", 1)[0]  # "TorqueCmd"
    i_fv, i_mac = codec.indices(f"{prefix}_Freshness", f"{prefix}_MAC")
    fv, mac = codec.signals[i_fv], codec.signals[i_mac]
    if (fv.length, mac.length, mac.start % 8, fv.signed, mac.signed) != (32, 32, 0, False,
                                                                         False) \
            or mac.start + 32 != 8 * codec.length or fv.start + 32 != mac.start:
        raise DbcError(f"{codec.name}: the secured profile needs {prefix}_Freshness (32 bits) "
                       f"and then {prefix}_MAC (32 bits) as the frame's last 8 bytes")
    return i_fv, i_mac, mac.start // 8


SECURED_MESSAGES = ("TORQUE_COMMAND", "ENCODER_FEEDBACK")


def check_secured_profile(codec: Codec) -> None:
    """The secured DBC's 1 kHz messages are CAN FD frames with freshness + MAC at the end."""
    for name in SECURED_MESSAGES:
        m = codec[name]
        if not m.is_fd:
            raise DbcError(f"{codec.path}: {name} is not a CAN FD frame (VFrameFormat)")
        _secured_layout(m)


class _Mac:
    def __init__(self, key: bytes, data_id: int) -> None:
        self._base = CMAC(algorithms.AES(key))
        self._base.update(data_id.to_bytes(2, "little"))

    def tag(self, authenticated: bytes | bytearray | memoryview) -> bytes:
        c = self._base.copy()
        c.update(bytes(authenticated))
        return c.finalize()[:MAC_BYTES]


class SecuredTransmitter:
    def __init__(self, codec: MessageCodec, key: bytes, freshness: int | None = None,
                 clock_us: Callable[[], int] | None = None) -> None:
        self.codec = codec
        self.i_fv, self.i_mac, self.mac_at = _secured_layout(codec)
        self.values: list[float] = [0.0] * len(codec.signals)
        self.buffer = bytearray(codec.length)
        self.counter = 0
        self.clock_us = clock_us
        start = int.from_bytes(os.urandom(4), "little") if freshness is None else freshness
        self.freshness = start % FV_MOD  # the next frame's (counter mode)
        self._last = -1
        self._mac = _Mac(key, codec.data_id)

    def pack(self) -> bytearray:
        codec, v = self.codec, self.values
        if self.clock_us is not None:
            fv = self.clock_us() % FV_MOD
            if self._last >= 0 and not 0 < (fv - self._last) % FV_MOD < HALF:
                fv = (self._last + 1) % FV_MOD  # two frames in one microsecond: still newer
        else:
            fv = self.freshness
            self.freshness = (fv + 1) % FV_MOD
        self._last = fv
        v[codec.counter_index] = self.counter
        v[self.i_fv] = fv
        v[self.i_mac] = 0
        codec.encode(v, self.buffer)  # lays the frame out; encoded again with the MAC below
        tag = self._mac.tag(memoryview(self.buffer)[1:self.mac_at])
        v[self.i_mac] = int.from_bytes(tag, "little")
        codec.encode(v, self.buffer)
        self.counter = (self.counter + 1) % codec.counter_modulus
        return self.buffer


class SecuredReceiver:
    def __init__(self, codec: MessageCodec, key: bytes, max_delta: int = 3,
                 clock_us: Callable[[], int] | None = None,
                 window_us: int = 1_000_000) -> None:
        self.codec = codec
        self.i_fv, self.i_mac, self.mac_at = _secured_layout(codec)
        self.max_delta = max_delta
        self.clock_us, self.window_us = clock_us, window_us
        self.values: list[float] = [0.0] * len(codec.signals)
        self._scratch: list[float] = [0.0] * len(codec.signals)
        self.freshness = -1  # last accepted
        self.last_counter = -1
        self.accepted = 0
        self.lost = 0
        self.rejected = [0] * len(Status)
        self._mac = _Mac(key, codec.data_id)

    def accept(self, data: bytes | bytearray, now_ns: int = 0) -> Status:
        status = self._judge(data)
        if status == Status.OK:
            self._scratch, self.values = self.values, self._scratch
            self.accepted += 1
            return Status.OK
        self.rejected[status] += 1
        return status

    def _judge(self, data: bytes | bytearray) -> Status:
        scratch = self._scratch
        status = self.codec.decode(data, scratch)
        if status != Status.OK:
            return Status(status)
        fv = int(scratch[self.i_fv])
        if self.freshness >= 0:
            step = (fv - self.freshness) % FV_MOD
            if step == 0:
                return Status.STALE
            if step >= HALF:
                return Status.REPLAYED
        if self.clock_us is not None:
            age = (self.clock_us() - fv) % FV_MOD
            if min(age, FV_MOD - age) > self.window_us:
                return Status.REPLAYED  # recorded (or sent) outside the freshness window
        if self._mac.tag(memoryview(data)[1:self.mac_at]) != \
                bytes(data[self.mac_at:self.mac_at + MAC_BYTES]):
            return Status.BAD_MAC
        self.freshness = fv  # authentic and newer: it advances even when the counter jumped
        counter = int(scratch[self.codec.counter_index])
        previous, self.last_counter = self.last_counter, counter
        if previous >= 0:
            delta = (counter - previous) % self.codec.counter_modulus
            if delta == 0 or delta > self.max_delta:
                return Status.COUNTER_JUMP
            self.lost += delta - 1
        return Status.OK
