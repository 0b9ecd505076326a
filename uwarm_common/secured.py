"""Secured CAN FD profile of the cyclic frames (dbc/uwarm_fd_secoc.dbc), SecOC style.

Bytes 0..7 are the classic frame (E2E CRC, alive counter, signals), then ``*_Freshness`` (the
low 32 bits of the freshness value) and ``*_MAC`` = the first 4 bytes of AES-128-CMAC(key,
data ID (2 bytes LE) | freshness high part (4 bytes LE) | bytes 1..11).  The receiver checks
the E2E layer, then that the freshness is newer than the last accepted one (REPLAYED
otherwise, STALE if equal; serial-number order, RFC 1982, for the counter), then the MAC
(BAD_MAC), then the alive counter for lost frames (COUNTER_JUMP above ``max_delta``).  A
recorded frame never verifies again, and a node without the key cannot make one (2^-32 per
try).

Two freshness sources:
* ``clock_us`` given (both ends): the freshness value is the sender's clock in microseconds;
  the frame carries its low 32 bits, the MAC covers the rest (SecOC's truncated freshness:
  the receiver rebuilds the full value as the one nearest its own clock), and the receiver
  refuses a frame more than ``window_us`` (1 s) from its own clock - so a frame recorded more
  than ~1 s earlier is refused even by a receiver that has just started, also one recorded a
  whole number of 2^32 us (71.6 min) earlier.  Needs clocks agreeing within the window (one
  host: CLOCK_REALTIME; separate ECUs: PTP/NTP).  What the nodes use (``node_clock_us``).
* otherwise a counter (+1 per frame, random start, high part 0): no clock needed, but a
  receiver that starts while an attacker replays trusts the first authentic frame it sees.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from uwarm_common.codec import Codec, DbcError, MessageCodec, Receiver, Status
from uwarm_common.data_files import data_path
from uwarm_common.protocol import bound_receiver
from uwarm_common.secoc import MAC_BYTES, KeyFileError, load_key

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
FD_DBC_PATH = data_path("uwarm_fd_secoc.dbc")  # package data; in the repo a symlink
FRAME_KEY_ENV = "UWARM_FD_KEY_FILE"


def check_secured_profile(codec: Codec) -> None:
    """The secured DBC's 1 kHz messages are CAN FD frames with freshness + MAC at the end."""
    for name in SECURED_MESSAGES:
        m = codec[name]
        if not m.is_fd:
            raise DbcError(f"{codec.path}: {name} is not a CAN FD frame (VFrameFormat)")
        _secured_layout(m)


def node_clock_us() -> int:
    """The nodes' freshness clock: CLOCK_REALTIME in microseconds (the same in every process
    of one host; separate ECUs need synchronised clocks)."""
    return time.time_ns() // 1000


def is_secured(codec: Codec) -> bool:
    """The DBC's cyclic frames are CAN FD frames: the secured profile."""
    return any(codec[name].is_fd for name in SECURED_MESSAGES)


def check_profile_choice(codec: Codec, fd: bool) -> None:
    """``--fd`` and the DBC agree: --fd needs the secured DBC, the secured DBC needs --fd."""
    secured = is_secured(codec)
    if fd and not secured:
        raise DbcError(f"{codec.path}: --fd runs the secured CAN FD profile, but this DBC's "
                       "TORQUE_COMMAND is a classic frame (use dbc/uwarm_fd_secoc.dbc, or "
                       "leave --dbc out)")
    if secured and not fd:
        raise DbcError(f"{codec.path}: this DBC is the secured CAN FD profile: give --fd "
                       "(and a key: --fd-key-file)")
    if secured:
        check_secured_profile(codec)


def frame_key(configured: str | None) -> bytes:
    """The secured profile's key: ``--fd-key-file``, else $UWARM_FD_KEY_FILE; there is no
    secured profile without one."""
    path = configured or os.environ.get(FRAME_KEY_ENV, "")
    if not path:
        raise KeyFileError(f"--fd: the secured CAN FD profile needs a key: --fd-key-file FILE "
                           f"or ${FRAME_KEY_ENV} (16 bytes or 32 hex digits, mode 600)")
    return load_key(path)


def cyclic_receiver(codec: Codec, name: str, max_delta: int, key: bytes | None,
                    sync_gap_ns: int | None = None) -> Receiver | SecuredReceiver:
    """A node's receiver of the peer's 1 kHz stream: freshness-bound classic (no key), or
    secured with the nodes' clock freshness (key)."""
    if key is None:
        return bound_receiver(codec, name, max_delta, sync_gap_ns=sync_gap_ns)
    return SecuredReceiver(codec[name], key, max_delta, clock_us=node_clock_us)


class _Mac:
    def __init__(self, key: bytes, data_id: int) -> None:
        self._base = CMAC(algorithms.AES(key))
        self._base.update(data_id.to_bytes(2, "little"))

    def tag(self, high: int, authenticated: bytes | bytearray | memoryview) -> bytes:
        c = self._base.copy()
        c.update((high & 0xFFFFFFFF).to_bytes(4, "little") + bytes(authenticated))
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

    epoch = 0  # no epoch to publish: the freshness value is in the frame

    def pack(self) -> bytearray:
        codec, v = self.codec, self.values
        if self.clock_us is not None:
            full = self.clock_us()
            if full <= self._last:
                full = self._last + 1  # two frames in one microsecond: still newer
        else:
            full = self.freshness
            self.freshness = (full + 1) % FV_MOD
        self._last = full
        v[codec.counter_index] = self.counter
        v[self.i_fv] = full % FV_MOD
        v[self.i_mac] = 0
        codec.encode(v, self.buffer)  # lays the frame out; encoded again with the MAC below
        tag = self._mac.tag(full >> 32, memoryview(self.buffer)[1:self.mac_at])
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
        self.freshness = -1  # last accepted (full value in clock mode)
        self.last_counter = -1
        self.accepted = 0
        self.lost = 0
        self.rejected = [0] * len(Status)
        self._mac = _Mac(key, codec.data_id)

    needs_sync = False  # the freshness value is in the frame: nothing to synchronise on

    def synchronise(self, epoch: int) -> None:
        """Nothing to do (the classic bound receiver's interface)."""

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
        if self.clock_us is not None:
            now = self.clock_us()
            fv = now + ((fv - now + HALF) % FV_MOD - HALF)  # the full value nearest our clock
            if abs(fv - now) > self.window_us:
                return Status.REPLAYED  # recorded (or sent) outside the freshness window
            if self.freshness >= 0 and fv <= self.freshness:
                return Status.STALE if fv == self.freshness else Status.REPLAYED
        elif self.freshness >= 0:
            step = (fv - self.freshness) % FV_MOD
            if step == 0:
                return Status.STALE
            if step >= HALF:
                return Status.REPLAYED
        if self._mac.tag(fv >> 32, memoryview(data)[1:self.mac_at]) != \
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
