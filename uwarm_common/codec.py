"""Frame codecs compiled from the DBC at start-up.

cantools is the DBC model and the reference; its generic encoder costs ~5-15 us a frame, too
much for two frames per millisecond in Python.  So each message gets a pair of functions
*generated* from its DBC layout (bit positions, scaling, ranges: nothing is typed in twice),
compiled once, that pack to and unpack from one 64-bit integer.  Encoding clamps every value
to its DBC range (NaN -> 0) and fills the E2E CRC; decoding checks the length and the CRC and
writes physical values into a caller-owned list.  Alive counters are checked by ``Receiver``.

Conventions read from the DBC: a signal named ``*_CRC`` (8 bits at bit 0) is the CRC, one
named ``*_Counter`` the alive counter (its width, hence the counter modulus, comes from the
DBC), and the message attribute ``E2EDataID`` the data ID.  All signals are little-endian
(Intel); every layout rule is checked at load (``dbc_check``) and a DBC that breaks one is
refused.  Decoding rejects a raw value outside the signal's DBC range (OUT_OF_RANGE).

Freshness (optional, per stream): a ``Transmitter(codec, freshness=...)`` keeps a wide
freshness value FV whose low bits are the wire counter; the CRC also covers the FV's high part
(the *epoch*, never on the wire; SecOC's truncated-FV scheme with the CRC in place of the MAC).
A ``Receiver(..., bound=True)`` learns the epoch once from the sender's sync signal
(``synchronise``) and then tracks it, so a frame replayed from an earlier epoch fails its CRC
and one from the current epoch is REPLAYED.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Protocol, TypeVar

import cantools
import cantools.database

from uwarm_common.data_files import data_path
from uwarm_common.dbc_check import (
    DbcError,
    check_limit_inside,
    check_message,
    check_unique_data_ids,
    raw_limits,
    raw_of,
)
from uwarm_common.e2e import crc8_after, crc8_table

__all__ = ["DBC_PATH", "Codec", "DbcError", "MessageCodec", "Receiver", "SignalLayout", "Status",
           "Transmitter", "counts_to_rad", "load_codec", "new_freshness"]

DBC_PATH = data_path("uwarm.dbc")  # package data; in the repo a symlink to dbc/uwarm.dbc


class Status(IntEnum):
    """Outcome of receiving one frame.  Everything but OK is counted by the caller."""

    OK = 0
    UNKNOWN_ID = 1
    BAD_DLC = 2
    BAD_CRC = 3
    COUNTER_JUMP = 4
    STALE = 5  # the same alive counter again: a repeated or replayed frame
    NOT_DATA = 6  # remote, error or CAN FD frame where a classic data frame is expected
    OUT_OF_RANGE = 7  # valid CRC, but a raw value outside its signal's DBC range
    REPLAYED = 8  # bound stream: a valid frame of this epoch that is older than the last one
    NOT_SYNCED = 9  # bound stream: the sender's freshness epoch is not known yet
    RECEIVE_ERROR = 10  # the bus driver refused the frame itself (counted by the node)
    BAD_MAC = 11  # secured (CAN FD) profile: the truncated CMAC does not verify
    UNAUTHENTICATED = 12  # secured classic: a frame whose authenticator frame never came


# module names for the per-frame paths: an enum member's attribute lookup costs ~0.5 us here
_OK, _STALE, _COUNTER_JUMP = Status.OK, Status.STALE, Status.COUNTER_JUMP


@dataclass(frozen=True)
class SignalLayout:
    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    unit: str

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1


class EncodeFn(Protocol):
    def __call__(self, values: Sequence[float], out: bytearray, seed: int = ..., /) -> None: ...


class DecodeFn(Protocol):
    def __call__(self, data: bytes | bytearray, out: list[float], seed: int = ..., /) -> int: ...


class SignalIndex:
    """Where a signal sits in a codec's value list (the E2E and the plain codec)."""

    name: str
    signal_names: tuple[str, ...]

    def index(self, signal_name: str) -> int:
        try:
            return self.signal_names.index(signal_name)
        except ValueError:
            raise DbcError(f"{self.name} has no signal {signal_name!r}; "
                           f"it has {', '.join(self.signal_names)}") from None

    def indices(self, *signal_names: str) -> tuple[int, ...]:
        """Positions of several signals in the value list, looked up once at configure time."""
        return tuple(self.index(n) for n in signal_names)


class MessageCodec(SignalIndex):
    """Pack/unpack of one DBC message.  ``values`` are in ``signal_names`` order."""

    def __init__(self, message: cantools.database.Message) -> None:
        check_message(message)
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.is_fd: bool = bool(message.is_fd)
        self.cycle_time_ms: int | None = message.cycle_time
        layouts = []
        crc: SignalLayout | None = None
        for sig in message.signals:
            layout = SignalLayout(sig.name, sig.start, sig.length, sig.is_signed,
                                  float(sig.scale), float(sig.offset), float(sig.minimum or 0),
                                  float(sig.maximum or 0), sig.unit or "")  # checked above
            if sig.name.endswith("_CRC"):
                if sig.start != 0 or sig.length != 8 or sig.is_signed or crc is not None:
                    raise DbcError(f"{message.name}.{sig.name}: the CRC must be one unsigned "
                                   "8-bit signal at bit 0 (byte 0)")
                crc = layout
            else:
                layouts.append(layout)
        if crc is None:
            raise DbcError(f"{message.name}: no *_CRC signal")
        self.signals: tuple[SignalLayout, ...] = tuple(layouts)
        self.signal_names: tuple[str, ...] = tuple(s.name for s in layouts)
        counters = [i for i, s in enumerate(layouts) if s.name.endswith("_Counter")]
        if len(counters) != 1:
            raise DbcError(f"{message.name}: needs exactly one *_Counter signal")
        self.counter_index: int = counters[0]
        counter = layouts[self.counter_index]
        if counter.signed or counter.scale != 1 or counter.offset != 0 or counter.length < 2 \
                or (counter.minimum, counter.maximum) != (0, counter.mask):
            raise DbcError(f"{message.name}.{counter.name}: an alive counter must be unsigned, "
                           f"scale 1, offset 0, at least 2 bits and range [0|{counter.mask}] "
                           "(it wraps at the field width)")
        self.counter_width: int = counter.length
        self.counter_modulus: int = 1 << counter.length
        self.counter_start: int = counter.start
        attrs = message.dbc.attributes if message.dbc is not None else {}
        if "E2EDataID" not in attrs:
            raise DbcError(f"{message.name}: no E2EDataID attribute")
        self.data_id: int = int(attrs["E2EDataID"].value)
        self._seeds: dict[int, int] = {}
        self.encode: EncodeFn
        self.decode: DecodeFn
        self.encode, self.decode = _compile(self)

    def signal(self, signal_name: str) -> SignalLayout:
        return self.signals[self.index(signal_name)]

    def require_inside(self, signal_name: str, low: float, high: float, what: str) -> None:
        """A node's clamp on this signal (e.g. +-tau_max) must lie inside its DBC range, or
        the DBC, not the node, would decide the limit: DbcError naming both."""
        s = self.signal(signal_name)
        check_limit_inside(f"{self.name}.{signal_name}", low, high, s.minimum, s.maximum, what)

    def crc_seed(self, epoch: int | None = None) -> int:
        """CRC register after the implicit header: the data ID, then (bound streams) the
        freshness epoch as 4 bytes.  ``None`` = unbound (today's E2E header)."""
        key = -1 if epoch is None else epoch
        seed = self._seeds.get(key)
        if seed is None:
            header = self.data_id.to_bytes(2, "little")
            if epoch is not None:
                header += (epoch & 0xFFFFFFFF).to_bytes(4, "little")
            seed = crc8_after(header)
            if len(self._seeds) > 64:
                self._seeds.clear()
            self._seeds[key] = seed
        return seed

    def wire_counter(self, data: bytes | bytearray) -> int:
        """The alive counter straight from the bytes (before any CRC check)."""
        return (int.from_bytes(data, "little") >> self.counter_start) & (self.counter_modulus - 1)


def _compile(codec: MessageCodec) -> tuple[EncodeFn, DecodeFn]:
    """Generate straight-line Python for this layout and compile it once."""
    n = codec.length
    # the CRC over bytes 1..n-1 unrolled, the table a local (a loop and a global cost ~40 %)
    enc = ["def encode(v, out, c=CRC0, T=TABLE):", "    x = 0"]
    dec = [
        "def decode(data, out, c=CRC0, T=TABLE):",
        f"    if len(data) != {n}:",
        "        return BAD_DLC",
        *(f"    c = T[c ^ data[{k}]]" for k in range(1, n)),
        "    if (c ^ 0xFF) != data[0]:",
        "        return BAD_CRC",
        "    x = int.from_bytes(data, 'little')",
    ]
    for i, s in enumerate(codec.signals):
        enc += encode_signal_lines(i, s)
        dec += raw_decode_lines(s)
        lo, hi = sorted((raw_of(s.minimum, s.scale, s.offset), raw_of(s.maximum, s.scale,
                                                                      s.offset)))
        if raw_limits(s.length, s.signed) != (lo, hi):
            dec += [f"    if r < {lo} or r > {hi}:", "        return OUT_OF_RANGE"]
        if s.offset == 0.0 and s.scale > 0.0:  # r * scale + 0.0, bit for bit (no -0.0)
            dec.append(f"    out[{i}] = r * {s.scale!r}")
        else:
            dec.append(f"    out[{i}] = r * {s.scale!r} + {s.offset!r}")
    enc += [
        f"    b = x.to_bytes({n}, 'little')",
        *(f"    c = T[c ^ b[{k}]]" for k in range(1, n)),
        "    out[:] = b",
        "    out[0] = c ^ 0xFF",
    ]
    dec.append("    return OK")
    namespace: dict[str, object] = {
        "TABLE": crc8_table(),
        "CRC0": crc8_after(codec.data_id.to_bytes(2, "little")),
        "BAD_DLC": int(Status.BAD_DLC),
        "BAD_CRC": int(Status.BAD_CRC),
        "OUT_OF_RANGE": int(Status.OUT_OF_RANGE),
        "OK": int(Status.OK),
    }
    return compile_pair(enc, dec, f"<codec {codec.name}>", namespace)  # type: ignore[return-value]


def encode_signal_lines(i: int, s: SignalLayout) -> list[str]:
    """Generated encoder lines for value ``v[i]``: NaN -> 0, clamped to the DBC range, packed
    into ``x``."""
    # (p - 0.0) / 1.0 is p, bit for bit (-0.0 too): the common integer signal skips both
    raw = "round(p)" if (s.offset, s.scale) == (0.0, 1.0) \
        else f"round((p - {s.offset!r}) / {s.scale!r})"
    return [
        f"    p = v[{i}]",
        "    if p != p:",
        "        p = 0.0",  # NaN never reaches the wire
        f"    p = {s.minimum!r} if p < {s.minimum!r} else ({s.maximum!r} if p > {s.maximum!r}"
        " else p)",
        f"    x |= ({raw} & {s.mask}) << {s.start}",
    ]


def raw_decode_lines(s: SignalLayout) -> list[str]:
    """Generated decoder lines leaving the signal's raw value, sign-extended, in ``r``."""
    lines = [f"    r = (x >> {s.start}) & {s.mask}"]
    if s.signed:
        lines += [f"    if r >= {1 << (s.length - 1)}:", f"        r -= {1 << s.length}"]
    return lines


def compile_pair(enc: list[str], dec: list[str], filename: str,
                 namespace: dict[str, object]) -> tuple[object, object]:
    """Compile the generated ``encode`` and ``decode`` once, with ``namespace`` as globals."""
    source = "\n".join(enc) + "\n\n" + "\n".join(dec) + "\n"
    exec(compile(source, filename, "exec"), namespace)  # noqa: S102
    return namespace["encode"], namespace["decode"]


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


class Receiver:
    """One incoming stream: length, CRC, then the alive counter (E2E profile 1 style).

    A counter step of 1 is fresh; 2..max_delta is accepted with the missing frames counted as
    lost; 0 is a repeat (STALE); anything larger is a COUNTER_JUMP, after which the receiver
    resynchronises on the next frame.  ``values`` is only overwritten by accepted frames.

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
        self._rehearsal: list[float] = [0.0] * len(codec.signals)
        # a subclass that judges more than the CRC (secured classic: the MAC, in its own
        # ``_decode_at``) must never be decided by the plain decode: full path always
        self._fast = self.fast_path and type(self)._decode_at is Receiver._decode_at \
            and type(self)._judge is Receiver._judge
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


class Codec:
    """All messages of a DBC, by name and by frame ID."""

    def __init__(self, database: cantools.database.Database, path: Path | None = None) -> None:
        self.database = database
        self.path = path
        self.messages: dict[str, MessageCodec] = {}
        self.by_id: dict[int, MessageCodec] = {}
        for message in database.messages:
            codec = MessageCodec(message)
            self.messages[message.name] = codec
            self.by_id[message.frame_id] = codec
        check_unique_data_ids((c.name, c.data_id) for c in self.messages.values())

    def __getitem__(self, name: str) -> MessageCodec:
        try:
            return self.messages[name]
        except KeyError:
            where = f" ({self.path})" if self.path else ""
            raise DbcError(f"the DBC{where} has no message {name!r}; it has "
                           f"{', '.join(self.messages)}") from None

    def encoder_counts_per_rev(self, message: str, signal: str) -> int:
        sig = self.database.get_message_by_name(message).get_signal_by_name(signal)
        attrs = sig.dbc.attributes if sig.dbc is not None else {}
        if "EncoderCountsPerRev" not in attrs or int(attrs["EncoderCountsPerRev"].value) <= 0:
            raise DbcError(f"{message}.{signal}: no EncoderCountsPerRev attribute")
        return int(attrs["EncoderCountsPerRev"].value)


def load_codec(path: str | Path | None = None) -> Codec:
    """Load and compile a DBC (strict mode).  Errors name the file."""
    return build_from_dbc(Path(path) if path is not None else DBC_PATH, Codec)


CodecT = TypeVar("CodecT")


def build_from_dbc(dbc: Path, build: Callable[[cantools.database.Database, Path], CodecT]
                   ) -> CodecT:
    """Load a DBC file (strict mode) and build a codec of it; every error names the file."""
    try:
        database = cantools.database.load_file(str(dbc), strict=True)
    except FileNotFoundError:
        raise DbcError(f"DBC file not found: {dbc}") from None
    except Exception as exc:  # cantools raises several types for a bad file
        raise DbcError(f"{dbc}: cannot load DBC: {exc}") from exc
    if not isinstance(database, cantools.database.Database):
        raise DbcError(f"{dbc}: not a CAN database")
    try:
        return build(database, dbc)
    except DbcError as exc:
        raise DbcError(f"{dbc}: {exc}") from None


def new_freshness() -> int:
    """A random 32-bit start for a bound stream's freshness value: a new session's epochs are
    unrelated to any recorded session's."""
    return int.from_bytes(os.urandom(4), "little")


def counts_to_rad(counts: float, counts_per_rev: int) -> float:
    return counts * (2.0 * math.pi / counts_per_rev)
