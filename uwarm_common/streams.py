"""One stream of a DBC message, in and out: its E2E state and its typed views.

**In** (``Receiver``): length, CRC, then the alive counter (E2E profile 1 style), or for a
bound stream the freshness value (``BoundStream``); every outcome a ``Status``.
**Out** (``Transmitter``): the alive counter and, for a bound stream, the freshness value
whose epoch the CRC covers.  **Typed** (the ``*Frames`` views, at the end): each resolves its
message's signal positions once; ``pack`` fills the stream's sender from a typed value
(``JointFeedback``, ``TorqueCommand``, ...) and returns the frame, ``unpack`` fills a typed
value from a receiver's decoded signals.  Who else talks on a stream: ``port``'s watches.

The bound stream's freshness check.  The freshness value FV is a wide counter whose low
bits are the wire's alive counter; the CRC also covers its high part, the *epoch*, never on
the wire (SecOC's truncated-FV scheme with the CRC in place of the MAC).  A bound
``Transmitter`` publishes its epoch in its sync signal (the node's challenge frame); the
receiver learns it once and then tracks it.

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

import os
from typing import Protocol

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


# module names for the per-frame paths: an enum member's attribute lookup costs ~0.5 us here
_STALE, _COUNTER_JUMP = Status.STALE, Status.COUNTER_JUMP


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


# ------------------------------------------------------------------ the frames' typed views
class Messages(Protocol):
    """What a view reads its message from (``codec.Codec``): the DBC's messages by name."""

    def __getitem__(self, name: str, /) -> MessageCodec: ...


class Sender(Protocol):
    """A cyclic stream's sender: this module's ``Transmitter``, or ``secured``'s."""

    values: list[float]
    counter: int
    codec: MessageCodec

    @property
    def epoch(self) -> int: ...  # what the sender's challenge frame publishes

    def pack(self) -> bytearray: ...


class JointFeedback:
    """ENCODER_FEEDBACK: the plant's joint angles in counts and its health bits."""

    __slots__ = ("counter", "counts1", "counts2", "watchdog_tripped", "plant_fault",
                 "lockstep", "lagging", "arrival_ns")

    def __init__(self) -> None:
        self.counter = -1  # -1: none received yet
        self.counts1 = self.counts2 = 0.0
        self.watchdog_tripped = self.plant_fault = self.lockstep = False
        self.lagging = False  # the emulator stalled before this frame: one period, not more
        self.arrival_ns = 0


class TorqueCommand:
    """TORQUE_COMMAND: both joints' torques, enable, and the feedback counter they answer."""

    __slots__ = ("counter", "tau1", "tau2", "enable", "echo_counter", "arrival_ns")

    def __init__(self) -> None:
        self.counter = -1
        self.tau1 = self.tau2 = 0.0
        self.enable = False
        self.echo_counter = 0
        self.arrival_ns = 0


class OperatorEvent:
    """OPERATOR_COMMAND: one command (protocol.OpCommand), its law argument and, when the
    receiving node refused it before acting (authentication), why (protocol.Refusal)."""

    __slots__ = ("command", "law", "refusal")

    def __init__(self, command: int = 0, law: int = 0, refusal: int = 0) -> None:
        self.command = command
        self.law = law
        self.refusal = refusal


class Challenge:
    """*_CHALLENGE: the node's current nonce, its last refusal, and the epoch of its bound
    cyclic stream (receivers synchronise on it)."""

    __slots__ = ("nonce", "refusal", "epoch")

    def __init__(self) -> None:
        self.nonce = self.refusal = self.epoch = 0


class ControllerStatus:
    """CONTROLLER_STATUS + CONTROLLER_SURFACE + CONTROLLER_TRACKING, sent together."""

    __slots__ = ("state", "law", "fault", "overruns", "rejected", "s1", "s2", "kfuzz1",
                 "kfuzz2", "e1", "e2", "ref_time", "trajectory_running")

    def __init__(self) -> None:
        self.state = self.law = self.fault = self.overruns = self.rejected = 0
        self.s1 = self.s2 = self.kfuzz1 = self.kfuzz2 = self.e1 = self.e2 = 0.0
        self.ref_time = 0.0
        self.trajectory_running = True


class PlantStatus:
    """PLANT_STATUS; ``estopped`` goes in PLANT_VERDICT only (sent with it)."""

    __slots__ = ("watchdog_tripped", "watchdog_latched", "lockstep", "lagging", "faults_active",
                 "sim_time", "rejected", "estopped")

    def __init__(self) -> None:
        self.watchdog_tripped = self.lockstep = self.lagging = False
        self.watchdog_latched = self.estopped = False
        self.faults_active = 0
        self.sim_time = 0.0
        self.rejected = 0


class FeedbackFrames:
    def __init__(self, codec: Messages, tx: Sender | None = None) -> None:
        """``tx``: the stream's sender (``frames.stream_sender``: bound or secured); plain
        E2E by default."""
        self.message = m = codec["ENCODER_FEEDBACK"]
        self.tx = tx or Transmitter(m)
        (self.i_counter, self.i_j1, self.i_j2, self.i_wd, self.i_fault,
         self.i_lockstep, self.i_lagging) = m.indices(
            "Encoder_Counter", "Encoder_Joint1", "Encoder_Joint2", "Encoder_WatchdogTripped",
            "Encoder_PlantFault", "Encoder_Lockstep", "Encoder_Lagging")

    def pack(self, fb: JointFeedback) -> bytearray:
        """Encode with the next alive counter (written back into ``fb.counter``)."""
        v = self.tx.values
        v[self.i_j1], v[self.i_j2] = fb.counts1, fb.counts2
        v[self.i_wd] = 1 if fb.watchdog_tripped else 0
        v[self.i_fault] = 1 if fb.plant_fault else 0
        v[self.i_lockstep] = 1 if fb.lockstep else 0
        v[self.i_lagging] = 1 if fb.lagging else 0
        fb.counter = self.tx.counter
        return self.tx.pack()

    def unpack(self, values: list[float], fb: JointFeedback) -> None:
        fb.counter = int(values[self.i_counter])
        fb.counts1, fb.counts2 = values[self.i_j1], values[self.i_j2]
        fb.watchdog_tripped = values[self.i_wd] != 0
        fb.plant_fault = values[self.i_fault] != 0
        fb.lockstep = values[self.i_lockstep] != 0
        fb.lagging = values[self.i_lagging] != 0


class TorqueFrames:
    def __init__(self, codec: Messages, tx: Sender | None = None) -> None:
        """``tx``: as ``FeedbackFrames``'s."""
        self.message = m = codec["TORQUE_COMMAND"]
        self.tx = tx or Transmitter(m)
        self.i_counter, self.i_echo, self.i_j1, self.i_j2, self.i_en = m.indices(
            "TorqueCmd_Counter", "TorqueCmd_EchoCounter", "TorqueCmd_Joint1",
            "TorqueCmd_Joint2", "TorqueCmd_Enable")
        j1 = m.signal("TorqueCmd_Joint1")
        self.range = (j1.minimum, j1.maximum)

    def pack(self, cmd: TorqueCommand) -> bytearray:
        v = self.tx.values
        v[self.i_j1], v[self.i_j2] = cmd.tau1, cmd.tau2
        v[self.i_en] = 1 if cmd.enable else 0
        v[self.i_echo] = cmd.echo_counter
        cmd.counter = self.tx.counter
        return self.tx.pack()

    def unpack(self, values: list[float], cmd: TorqueCommand) -> None:
        cmd.counter = int(values[self.i_counter])
        cmd.tau1, cmd.tau2 = values[self.i_j1], values[self.i_j2]
        cmd.enable = values[self.i_en] >= 0.5
        cmd.echo_counter = int(values[self.i_echo])


class OperatorFrames:
    def __init__(self, codec: Messages) -> None:
        self.message = m = codec["OPERATOR_COMMAND"]
        self.tx = Transmitter(m)
        self.i_cmd, self.i_law = m.indices("OpCmd_Command", "OpCmd_Law")

    def pack(self, event: OperatorEvent) -> bytearray:
        self.tx.values[self.i_cmd] = event.command
        self.tx.values[self.i_law] = event.law
        return self.tx.pack()

    def unpack(self, values: list[float], event: OperatorEvent) -> None:
        event.command = int(values[self.i_cmd])
        event.law = int(values[self.i_law])


class ChallengeFrames:
    """CONTROLLER_CHALLENGE or PLANT_CHALLENGE (``prefix`` Ctrl / Plant)."""

    def __init__(self, codec: Messages, message: str) -> None:
        self.tx = Transmitter(codec[message])
        self.message = m = self.tx.codec
        prefix = {"CONTROLLER_CHALLENGE": "CtrlChallenge", "PLANT_CHALLENGE": "PlantChallenge"}[
            message]
        epoch = "TorqueEpoch" if message == "CONTROLLER_CHALLENGE" else "EncoderEpoch"
        self.i_nonce, self.i_refusal, self.i_epoch = m.indices(
            f"{prefix}_Nonce", f"{prefix}_LastRefusal", f"{prefix}_{epoch}")

    def pack(self, ch: Challenge) -> bytearray:
        v = self.tx.values
        v[self.i_nonce], v[self.i_refusal], v[self.i_epoch] = ch.nonce, ch.refusal, ch.epoch
        return self.tx.pack()

    def unpack(self, values: list[float], ch: Challenge) -> None:
        ch.nonce = int(values[self.i_nonce])
        ch.refusal = int(values[self.i_refusal])
        ch.epoch = int(values[self.i_epoch])


class ControllerStatusFrames:
    """The controller's three 100 Hz frames, packed from one ``ControllerStatus``."""

    def __init__(self, codec: Messages) -> None:
        self.status = Transmitter(codec["CONTROLLER_STATUS"])
        self.surface = Transmitter(codec["CONTROLLER_SURFACE"])
        self.tracking = Transmitter(codec["CONTROLLER_TRACKING"])
        self._i_status = self.status.codec.indices(
            "CtrlStatus_State", "CtrlStatus_Law", "CtrlStatus_FaultReason",
            "CtrlStatus_Overruns", "CtrlStatus_Rejected")
        self._i_surface = self.surface.codec.indices(
            "CtrlSurface_S1", "CtrlSurface_S2", "CtrlSurface_Kfuzz1", "CtrlSurface_Kfuzz2")
        self._i_tracking = self.tracking.codec.indices(
            "CtrlTracking_E1", "CtrlTracking_E2", "CtrlTracking_Time",
            "CtrlTracking_TrajectoryRunning")

    def pack_status(self, st: ControllerStatus) -> bytearray:
        v = self.status.values
        i_state, i_law, i_fault, i_over, i_rej = self._i_status
        v[i_state], v[i_law], v[i_fault] = st.state, st.law, st.fault
        v[i_over], v[i_rej] = st.overruns, st.rejected
        return self.status.pack()

    def pack_surface(self, st: ControllerStatus) -> bytearray:
        v = self.surface.values
        i_s1, i_s2, i_k1, i_k2 = self._i_surface
        v[i_s1], v[i_s2], v[i_k1], v[i_k2] = st.s1, st.s2, st.kfuzz1, st.kfuzz2
        return self.surface.pack()

    def pack_tracking(self, st: ControllerStatus) -> bytearray:
        v = self.tracking.values
        i_e1, i_e2, i_t, i_run = self._i_tracking
        v[i_e1], v[i_e2], v[i_t] = st.e1, st.e2, st.ref_time
        v[i_run] = 1 if st.trajectory_running else 0
        return self.tracking.pack()


class PlantStatusFrames:
    def __init__(self, codec: Messages) -> None:
        self.tx = Transmitter(codec["PLANT_STATUS"])
        self._i = self.tx.codec.indices(
            "PlantStatus_WatchdogTripped", "PlantStatus_Lockstep", "PlantStatus_FaultsActive",
            "PlantStatus_SimTime", "PlantStatus_Rejected", "PlantStatus_Lagging",
            "PlantStatus_WatchdogLatched")

    def pack(self, st: PlantStatus) -> bytearray:
        v = self.tx.values
        i_wd, i_ls, i_faults, i_time, i_rej, i_lag, i_latched = self._i
        v[i_wd] = 1 if st.watchdog_tripped else 0
        v[i_latched] = 1 if st.watchdog_latched else 0
        v[i_ls] = 1 if st.lockstep else 0
        v[i_lag] = 1 if st.lagging else 0
        v[i_faults], v[i_time], v[i_rej] = st.faults_active, st.sim_time, st.rejected
        return self.tx.pack()
