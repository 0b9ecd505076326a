"""A bound stream's freshness check (the part of ``receiver.Receiver`` for ``bound=True``).

The freshness value FV is a wide counter whose low bits are the wire's alive counter; the CRC
also covers its high part, the *epoch*, never on the wire (SecOC's truncated-FV scheme with the
CRC in place of the MAC).  A bound ``transmitter.Transmitter`` publishes its epoch in its sync
signal (the node's challenge frame); the receiver learns it once and then tracks it.

``bound=True`` (the sender is a bound ``Transmitter``): nothing is accepted before
``synchronise(epoch)`` (NOT_SYNCED).  Each frame's full freshness is reconstructed from the
last accepted one and checked through the CRC, so a replay from an earlier epoch fails the
CRC, a replay from this epoch is REPLAYED (STALE if it is the last frame again), and a jump
beyond ``max_delta`` is a COUNTER_JUMP that does not re-anchor (a colliding replay must
not move the epoch; only a sync does).  After ``resync_after_failures`` rejected frames
in a row, or a silence of ``sync_gap_ns`` (default: the time the counter needs to wrap
past the accepted window, from the DBC cycle time; needs ``now_ns``), the receiver asks for
a sync again (``needs_sync``): after such a gap the epoch cannot be inferred safely.

``latch_epoch_change=True`` (the nodes' receivers): the sender's epoch is the run's.  Once
a frame has been accepted, a sync value the same sender cannot have published (outside
the last accepted freshness .. what it can have sent since, by the DBC cycle time, plus
two counter wraps) is an epoch change: counted (``epoch_changes``) and latched
(``epoch_latched``): no re-sync, every frame refused NOT_SYNCED, until ``release_epoch``
(the operator's RESET).  A restarted sender, or a forger who sends a challenge frame,
cannot take over the stream by publishing a new epoch.
"""

from __future__ import annotations

from uwarm_common.message_codec import MessageCodec, Status

_OK = Status.OK  # a module name: an enum member's attribute lookup costs ~0.5 us per frame


class BoundStream:
    """The freshness state and checks of ``Receiver``; its ``_init_bound`` sets them up."""

    codec: MessageCodec
    max_delta: int
    values: list[float]
    _scratch: list[float]
    last_counter: int
    accepted: int
    lost: int
    rejected: list[int]
    bound: bool
    _modulus: int
    _last_accept_ns: int
    _fast: bool

    def _init_bound(self, codec: MessageCodec, max_delta: int, resync_after_failures: int,
                    epoch_bits: int, sync_gap_ns: int | None,
                    latch_epoch_change: bool) -> None:
        self.resync_after_failures = resync_after_failures
        self._fv_mask = (1 << (codec.counter_width + epoch_bits)) - 1
        self._epoch_mask = (1 << epoch_bits) - 1
        self._cycle_ns = (codec.cycle_time_ms or 0) * 1_000_000
        if sync_gap_ns is None:
            sync_gap_ns = (codec.counter_modulus - max_delta - 1) * self._cycle_ns
        self.sync_gap_ns = sync_gap_ns
        self.freshness = -1  # last accepted full freshness value (bound streams)
        self._sync_epoch = -1
        self._failures = 0
        self._fv = self._delta = 0  # the last judged frame's full freshness and step
        self._seed_epoch, self._seed = -1, 0  # the fast path's CRC seed, for this epoch
        self.latch_epoch_change = latch_epoch_change
        self.epoch_latched = False
        self.epoch_changes = 0
        self._run_fv = -1  # the run's last accepted freshness: kept over a re-sync
        self._run_ns = 0
        self._epoch_bits = epoch_bits

    @property
    def needs_sync(self) -> bool:
        return self.bound and self.freshness < 0 and self._sync_epoch < 0

    def synchronise(self, epoch: int, now_ns: int = 0) -> None:
        """The sender's published epoch (sync signal; ``now_ns``: when it arrived).  Used only
        while ``needs_sync``: a synchronised receiver tracks the epoch itself, so a replayed
        sync frame cannot move it.  With ``latch_epoch_change`` every sync is checked against
        the run's stream (see the class)."""
        epoch = int(epoch) & self._epoch_mask
        if self.latch_epoch_change and self._run_fv >= 0 \
                and not self._epoch_plausible(epoch, now_ns):
            self.epoch_changes += 1
            self.epoch_latched = True
            return
        if self.needs_sync and not self.epoch_latched:
            self._sync_epoch = epoch

    def _epoch_plausible(self, epoch: int, now_ns: int) -> bool:
        """Could the sender of the run's stream have published ``epoch`` now?  Its freshness
        only grows, by at most one frame per cycle (a quarter more for clock drift and phase
        lock), from the last one we accepted."""
        width = self.codec.counter_width
        ahead = 2 * self._modulus
        if now_ns > self._run_ns and self._cycle_ns:
            ahead += (now_ns - self._run_ns) * 5 // (4 * self._cycle_ns)
        low = self._run_fv >> width
        span = ((self._run_fv + 1 + ahead) >> width) - low
        if span >> self._epoch_bits:
            return True  # silent for longer than the epoch wraps: anything is possible
        return ((epoch - low) & self._epoch_mask) <= span

    def release_epoch(self) -> bool:
        """The operator's RESET: a latched epoch change is cleared and the stream starts
        afresh (the next sync is taken as the first).  True if one was latched."""
        if not self.epoch_latched:
            return False
        self.epoch_latched = False
        self.reset()
        self._run_fv = -1
        return True

    def _decode_at(self, data: bytes | bytearray, freshness: int) -> int:
        epoch = (freshness >> self.codec.counter_width) & self._epoch_mask
        return self.codec.decode(data, self._scratch, self.codec.crc_seed(epoch))

    def _accept_bound(self, data: bytes | bytearray, now_ns: int) -> Status:
        fv = self.freshness
        if self._fast and fv >= 0 and not self.epoch_latched \
                and not (self.sync_gap_ns and now_ns
                         and now_ns - self._last_accept_ns > self.sync_gap_ns):
            # the 1 kHz case, decided with no call but the decode: the next frame (a step of
            # 1..max_delta) of a synchronised stream.  Anything else, or a frame that fails,
            # takes the full path below, which judges it from the same state.
            codec = self.codec
            if len(data) == codec.length:
                delta = (((int.from_bytes(data, "little") >> codec.counter_start)
                          & (self._modulus - 1)) - fv) % self._modulus
                if 0 < delta <= self.max_delta:
                    fv = (fv + delta) & self._fv_mask
                    epoch = (fv >> codec.counter_width) & self._epoch_mask
                    if epoch != self._seed_epoch:
                        self._seed_epoch, self._seed = epoch, codec.crc_seed(epoch)
                    if codec.decode(data, self._scratch, self._seed) == _OK:
                        self._fv, self._delta = fv, delta
                        return self._accepted_bound(now_ns)
        return self._accept_bound_full(data, now_ns)

    def _accepted_bound(self, now_ns: int) -> Status:
        """The frame just judged (``_fv``, ``_delta``) is accepted."""
        fv = self._fv
        self.freshness = self._run_fv = fv
        self._run_ns = now_ns
        self.last_counter = fv & (self._modulus - 1)
        self._sync_epoch = -1
        self.lost += self._delta - 1
        self._scratch, self.values = self.values, self._scratch
        self.accepted += 1
        self._failures = 0
        self._last_accept_ns = now_ns
        return _OK

    def _accept_bound_full(self, data: bytes | bytearray, now_ns: int) -> Status:
        if self.epoch_latched:  # nothing counts until the operator's RESET
            self.rejected[Status.NOT_SYNCED] += 1
            return Status.NOT_SYNCED
        guess = -1
        if self.sync_gap_ns and self.freshness >= 0 and now_ns \
                and now_ns - self._last_accept_ns > self.sync_gap_ns:
            # silent too long.  If the sender stalled, its stream goes on where it stopped
            # (it counts frames it sent; the ordinary check below takes it).  If we stalled
            # and our socket dropped frames, it advanced one frame per cycle meanwhile: try
            # the epochs around that time guess (as after a sync) instead of waiting up to a
            # status period for its challenge frame.  Only a frame that passes moves the
            # anchor: a storm's random frames after a silence must not drop it.
            guess = self.freshness + (now_ns - self._last_accept_ns) // max(1, self._cycle_ns)
        status = self._judge(data)
        if guess >= 0 and self._cycle_ns and status in (Status.BAD_CRC, Status.COUNTER_JUMP):
            anchor, sync_epoch, ordinary = self.freshness, self._sync_epoch, status
            self.freshness = -1
            self._sync_epoch = ((guess >> self.codec.counter_width) - 1) & self._epoch_mask
            status = self._judge(data)
            if status != Status.OK:  # the anchor and the ordinary verdict stand
                self.freshness, self._sync_epoch, status = anchor, sync_epoch, ordinary
        if status == _OK:
            return self._accepted_bound(now_ns)
        self.rejected[status] += 1
        if status != Status.NOT_SYNCED:
            self._failures += 1
            if self._failures >= self.resync_after_failures:
                self.reset()
        return Status(status)

    def _judge(self, data: bytes | bytearray) -> int:
        """Status of one frame against the current anchor; its full freshness and step go
        to ``_fv`` and ``_delta`` (no tuple per frame on the 1 kHz path)."""
        codec = self.codec
        if len(data) != codec.length:
            return Status.BAD_DLC
        if self.freshness < 0 and self._sync_epoch < 0:
            return Status.NOT_SYNCED
        wire = codec.wire_counter(data)
        width, mod = codec.counter_width, self._modulus
        if self.freshness < 0:  # first frame after a sync: this epoch or the next two
            status: int = Status.BAD_CRC
            fv = -1
            for k in range(3):
                fv = (((self._sync_epoch + k) << width) | wire) & self._fv_mask
                status = self._decode_at(data, fv)
                if status != Status.BAD_CRC:
                    break
            self._fv, self._delta = fv, 1
            return status
        delta = (wire - self.freshness) % mod
        fv = (self.freshness + delta) & self._fv_mask
        self._fv, self._delta = fv, delta
        if delta == 0 or delta > self.max_delta:
            behind = (self.freshness - wire) % mod
            if self._decode_at(data, (self.freshness - behind) & self._fv_mask) == Status.OK:
                return Status.STALE if behind == 0 else Status.REPLAYED
            # ahead beyond max_delta: rejected; only a sync re-anchors a bound stream, so
            # no forged or colliding frame can move its epoch
            status = self._decode_at(data, fv)
            return Status.COUNTER_JUMP if status == Status.OK else status
        return self._decode_at(data, fv)

    def reset(self) -> None:
        self.last_counter = -1
        self.freshness = -1
        self._sync_epoch = -1
        self._failures = 0
