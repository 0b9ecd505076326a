"""Secured CAN FD profile of the cyclic frames (dbc/uwarm_fd_secoc.dbc), SecOC style.

Bytes 0..7 are the classic frame (E2E CRC, counter, signals), then ``*_Freshness`` (32 bits,
sent in full, +1 per frame) and ``*_MAC`` = the first 4 bytes of AES-128-CMAC(key, data ID |
bytes 1..11).  The receiver checks the E2E layer, then that the freshness is above the last
accepted one (REPLAYED otherwise, STALE if equal; a gap above ``max_gap`` is a COUNTER_JUMP),
then the MAC (BAD_MAC): a recorded frame never verifies again, however old, and a node
without the key cannot make one (2^-32 per try).
"""

from __future__ import annotations

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from uwarm_common.codec import DbcError, MessageCodec, Status
from uwarm_common.secoc import MAC_BYTES


def _secured_layout(codec: MessageCodec) -> tuple[int, int, int]:
    prefix = codec.signal_names[codec.counter_index].rsplit("_", 1)[0]  # "TorqueCmd"
    i_fv, i_mac = codec.indices(f"{prefix}_Freshness", f"{prefix}_MAC")
    fv, mac = codec.signals[i_fv], codec.signals[i_mac]
    if (fv.length, mac.length, mac.start % 8) != (32, 32, 0) or mac.start + 32 != 8 * \
            codec.length or fv.start + 32 != mac.start:
        raise DbcError(f"{codec.name}: the secured profile needs {prefix}_Freshness (32 bits) "
                       f"and then {prefix}_MAC (32 bits) as the frame's last 8 bytes")
    return i_fv, i_mac, mac.start // 8


class _Mac:
    def __init__(self, key: bytes, data_id: int) -> None:
        self._base = CMAC(algorithms.AES(key))
        self._base.update(data_id.to_bytes(2, "little"))

    def tag(self, authenticated: bytes | bytearray | memoryview) -> bytes:
        c = self._base.copy()
        c.update(bytes(authenticated))
        return c.finalize()[:MAC_BYTES]


class SecuredTransmitter:
    def __init__(self, codec: MessageCodec, key: bytes, freshness: int = 0) -> None:
        self.codec = codec
        self.i_fv, self.i_mac, self.mac_at = _secured_layout(codec)
        self.values: list[float] = [0.0] * len(codec.signals)
        self.buffer = bytearray(codec.length)
        self.counter = 0
        self.freshness = freshness & 0xFFFFFFFF
        self._mac = _Mac(key, codec.data_id)

    def pack(self) -> bytearray:
        codec, v = self.codec, self.values
        v[codec.counter_index] = self.counter
        v[self.i_fv] = self.freshness
        v[self.i_mac] = 0
        codec.encode(v, self.buffer)  # fills the layout; the CRC is redone below
        tag = self._mac.tag(memoryview(self.buffer)[1:self.mac_at])
        v[self.i_mac] = int.from_bytes(tag, "little")
        codec.encode(v, self.buffer)
        self.counter = (self.counter + 1) % codec.counter_modulus
        self.freshness = (self.freshness + 1) & 0xFFFFFFFF
        return self.buffer


class SecuredReceiver:
    def __init__(self, codec: MessageCodec, key: bytes, max_gap: int = 3) -> None:
        self.codec = codec
        self.i_fv, self.i_mac, self.mac_at = _secured_layout(codec)
        self.max_gap = max_gap
        self.values: list[float] = [0.0] * len(codec.signals)
        self._scratch: list[float] = [0.0] * len(codec.signals)
        self.freshness = -1  # last accepted; the first frame is trusted (see docs)
        self.accepted = 0
        self.lost = 0
        self.rejected = [0] * len(Status)
        self._mac = _Mac(key, codec.data_id)

    def accept(self, data: bytes | bytearray, now_ns: int = 0) -> Status:
        scratch = self._scratch
        status = self.codec.decode(data, scratch)
        if status == Status.OK:
            fv = int(scratch[self.i_fv])
            gap = fv - self.freshness if self.freshness >= 0 else 1
            if gap == 0:
                status = Status.STALE
            elif gap < 0:
                status = Status.REPLAYED
            elif self._mac.tag(memoryview(data)[1:self.mac_at]) != \
                    bytes(data[self.mac_at:self.mac_at + MAC_BYTES]):
                status = Status.BAD_MAC
            elif gap > self.max_gap:
                status = Status.COUNTER_JUMP
                self.freshness = fv  # authentic: re-anchor, as the classic receiver
            else:
                self.freshness = fv
                self.lost += gap - 1
        if status == Status.OK:
            self._scratch, self.values = self.values, scratch
            self.accepted += 1
            return Status.OK
        self.rejected[status] += 1
        return Status(status)
