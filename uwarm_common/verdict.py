"""The nodes' answers to the operator's tool, MAC'd: CONTROLLER_VERDICT and PLANT_VERDICT.

A challenge frame's refusal and a status frame's state are E2E frames anyone can forge, so
a tool that reads its verdict off them can be told "accepted ... ACTIVE" by a spoofer.  Each
node therefore sends, with every challenge frame, a verdict frame: its state (controller) or
latches (plant), its last refusal, the low byte of the nonce the last authenticated command
it judged answered, and the first 4 bytes of AES-128-CMAC(operator key, that nonce | data ID
| frame bytes 1..3 without the alive counter).  The tool knows the nonce it answered, so it
can check that the verdict is the node's and about its own command; a replay of an older
verdict answers another nonce.  Without a key the MAC is 0 (and the tool does not check).

The MAC changes only when the verdict does: it is recomputed then, not per frame.
"""

from __future__ import annotations

from uwarm_common.codec import Codec, Status
from uwarm_common.secoc import MAC_BYTES, cmac

PREFIX = {"CONTROLLER_VERDICT": "CtrlVerdict", "PLANT_VERDICT": "PlantVerdict"}


def verdict_mac(key: bytes, nonce: int, data_id: int, body: int) -> int:
    """The *_VERDICT MAC's raw value; ``body``: frame bytes 1..3 (counter bits zeroed) as a
    little-endian int."""
    message = (nonce & 0xFFFFFFFF).to_bytes(4, "little") + data_id.to_bytes(2, "little") \
        + body.to_bytes(3, "little")
    return int.from_bytes(cmac(key, message)[:MAC_BYTES], "little")


class VerdictFrames:
    """Packs (node) and checks (tool) one verdict message.  ``fields``: the message's signal
    names after its prefix, in the order ``pack`` takes the values."""

    def __init__(self, codec: Codec, message: str, key: bytes | None) -> None:
        self.codec = m = codec[message]
        self.key = key
        prefix = PREFIX[message]
        self.i_mac, self.i_hint, self.i_counter = m.indices(
            f"{prefix}_MAC", f"{prefix}_NonceHint", f"{prefix}_Counter")
        mac = m.signal(f"{prefix}_MAC")
        if (mac.start, mac.length) != (32, 32) or m.length != 8:
            raise ValueError(f"{message}: the MAC must fill bytes 4..7 of an 8-byte frame")
        counter = m.signal(f"{prefix}_Counter")
        # bytes 1..3 without the alive counter (the MAC stays put while the verdict does)
        self._body_mask = 0xFFFFFF & ~(((1 << counter.length) - 1) << (counter.start - 8))
        self.values = [0.0] * len(m.signals)
        self.buffer = bytearray(m.length)
        self.counter = 0
        self._cached = (-1, -1, 0)  # (nonce, body, mac)
        self.answered = 0  # the nonce of the last authenticated command the node judged

    def index(self, field: str) -> int:
        return self.codec.index(f"{PREFIX[self.codec.name]}_{field}")

    def _body(self, data: bytes | bytearray) -> int:
        return int.from_bytes(data[1:4], "little") & self._body_mask

    def pack(self) -> bytearray:
        """Encode ``values`` (set by the node) with the next counter, the hint and the MAC."""
        m, v, buf = self.codec, self.values, self.buffer
        nonce = self.answered
        v[self.i_counter] = self.counter
        v[self.i_hint] = nonce & 0xFF
        v[self.i_mac] = 0
        m.encode(v, buf)
        if self.key is not None:
            body = self._body(buf)
            cached_nonce, cached_body, mac = self._cached
            if (nonce, body) != (cached_nonce, cached_body):
                mac = verdict_mac(self.key, nonce, m.data_id, body)
                self._cached = (nonce, body, mac)
            v[self.i_mac] = mac
            m.encode(v, buf)
        self.counter = (self.counter + 1) % m.counter_modulus
        return buf

    def check(self, data: bytes | bytearray, nonce: int, out: list[float]) -> str:
        """The tool's side: "verified" (the node's answer about ``nonce``), "other" (a valid
        frame about another command: keep waiting), "forged" (about ``nonce`` but the MAC is
        wrong or missing), or "bad" (failed the E2E check).  Decoded values go to ``out``."""
        if self.codec.decode(data, out) != Status.OK:
            return "bad"
        if int(out[self.i_hint]) != nonce & 0xFF:
            return "other"
        if self.key is None:
            return "other"  # nothing to verify with
        mac = verdict_mac(self.key, nonce, self.codec.data_id, self._body(data))
        return "verified" if int(out[self.i_mac]) == mac else "forged"
