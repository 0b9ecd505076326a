"""One outgoing stream of a DBC message: the alive counter and, for a bound stream, the
freshness value whose epoch the CRC covers (see ``receiver``)."""

from __future__ import annotations

import os

from uwarm_common.message_codec import MessageCodec


class Transmitter:
    """One outgoing stream: fills the alive counter, owns the frame buffer.

    ``freshness`` (an int, e.g. ``new_freshness()``) makes it a bound stream: the counter is the
    low ``counter_width`` bits of a freshness value that advances by one per frame, and the CRC
    also covers its epoch (the high bits); publish ``epoch`` in the sync signal so receivers can
    synchronise.  Without it the stream is today's E2E profile-1 stream.
    """

    def __init__(self, codec: MessageCodec, freshness: int | None = None,
                 epoch_bits: int = 32) -> None:
        self.codec = codec
        self.values: list[float] = [0.0] * len(codec.signals)
        self.buffer = bytearray(codec.length)
        self._rehearsal = bytearray(codec.length)
        self.counter = 0
        self.bound = freshness is not None
        self._fv_mask = (1 << (codec.counter_width + epoch_bits)) - 1
        self.freshness = (freshness or 0) & self._fv_mask
        self._epoch = -1
        self._seed = codec.crc_seed(None)
        if self.bound:
            self.counter = self.freshness & (codec.counter_modulus - 1)

    @property
    def epoch(self) -> int:
        """Epoch of the next frame: the value a sync signal publishes."""
        return self.freshness >> self.codec.counter_width

    def rehearse(self) -> None:
        """``pack``'s encode once into a buffer of its own: no state changes (the rehearsal)."""
        self.codec.encode(self.values, self._rehearsal, self._seed)

    def pack(self) -> bytearray:
        """Encode ``self.values`` (the counter slot is overwritten) into ``self.buffer``."""
        codec = self.codec
        if self.bound:
            epoch = self.freshness >> codec.counter_width
            if epoch != self._epoch:
                self._epoch, self._seed = epoch, codec.crc_seed(epoch)
            self.freshness = (self.freshness + 1) & self._fv_mask
        self.values[codec.counter_index] = self.counter
        codec.encode(self.values, self.buffer, self._seed)
        self.counter = (self.counter + 1) & (codec.counter_modulus - 1)
        return self.buffer




def new_freshness() -> int:
    """A random 32-bit start for a bound stream's freshness value: a new session's epochs are
    unrelated to any recorded session's."""
    return int.from_bytes(os.urandom(4), "little")

