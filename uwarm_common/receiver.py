"""One incoming stream of a DBC message: length, CRC, then the alive counter (E2E profile 1
style), or for a bound stream the freshness value (``freshness``); every outcome a ``Status``.
"""

from __future__ import annotations

from uwarm_common.freshness import BoundStream
from uwarm_common.message_codec import MessageCodec, Status

# module names for the per-frame paths: an enum member's attribute lookup costs ~0.5 us here
_OK, _STALE, _COUNTER_JUMP = Status.OK, Status.STALE, Status.COUNTER_JUMP


class Receiver(BoundStream):
    """One incoming stream: length, CRC, then the alive counter (E2E profile 1 style).

    A counter step of 1 is fresh; 2..max_delta is accepted with the missing frames counted as
    lost; 0 is a repeat (STALE); anything larger is a COUNTER_JUMP, after which the receiver
    resynchronises on the next frame.  ``values`` is only overwritten by accepted frames.

    ``bound=True`` (the sender is a bound ``Transmitter``): freshness, epochs, replays and the
    epoch-change latch (``latch_epoch_change``), as ``freshness.BoundStream`` describes.
    """

    fast_path = True  # False: every frame by the full path (the tests' reference)

    def __init__(self, codec: MessageCodec, max_delta: int | None = 3,
                 resync_after_ns: int = 0, bound: bool = False,
                 resync_after_failures: int = 32, epoch_bits: int = 32,
                 sync_gap_ns: int | None = None, latch_epoch_change: bool = False) -> None:
        if max_delta is None:  # the most tolerant step the counter width allows
            max_delta = codec.counter_modulus - 2
        if not 1 <= max_delta <= codec.counter_modulus - 2:
            raise ValueError(f"max_delta must be in 1..{codec.counter_modulus - 2}")
        self.codec = codec
        self.max_delta = max_delta
        # Event streams (operator commands) may come from more than one tool, each with its
        # own counter: after this long without a frame the counter check starts afresh, so
        # only a repeat within the window counts as STALE.  0 = never (cyclic streams).
        self.resync_after_ns = resync_after_ns
        self._last_accept_ns = 0
        self.values: list[float] = [0.0] * len(codec.signals)
        self._scratch: list[float] = [0.0] * len(codec.signals)
        self.last_counter = -1
        self.accepted = 0
        self.lost = 0
        self.rejected = [0] * len(Status)
        self._modulus = codec.counter_modulus
        self.bound = bound
        self._init_bound(codec, max_delta, resync_after_failures, epoch_bits, sync_gap_ns,
                         latch_epoch_change)
        self._rehearsal: list[float] = [0.0] * len(codec.signals)
        # a subclass that judges more than the CRC (secured classic: the MAC, in its own
        # ``_decode_at``) must never be decided by the plain decode: full path always
        self._fast = self.fast_path and type(self)._decode_at is BoundStream._decode_at \
            and type(self)._judge is BoundStream._judge

    def accept(self, data: bytes | bytearray, now_ns: int = 0) -> Status:
        if self.bound:
            return self._accept_bound(data, now_ns)
        if self.resync_after_ns and now_ns - self._last_accept_ns > self.resync_after_ns:
            self.last_counter = -1
        scratch = self._scratch
        status = self.codec.decode(data, scratch)
        if status == 0:
            counter = int(scratch[self.codec.counter_index])
            if self.last_counter >= 0:
                delta = (counter - self.last_counter) % self._modulus
                if delta == 0:
                    status = _STALE
                elif delta > self.max_delta:
                    status = _COUNTER_JUMP
                else:
                    self.lost += delta - 1
            if status != _STALE:
                self.last_counter = counter  # a jump resynchronises
        if status == 0:
            self._scratch, self.values = self.values, scratch
            self.accepted += 1
            self._last_accept_ns = now_ns
            return _OK
        self.rejected[status] += 1
        return Status(status)

    def rehearse(self, data: bytes | bytearray) -> None:
        """The 1 kHz decode once on ``data`` (the last frame), into a list of its own: no
        state changes; warms the caches before a deadline (the runner's rehearsal)."""
        self.codec.decode(data, self._rehearsal, self._seed)
