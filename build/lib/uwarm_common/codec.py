"""Frame codecs compiled from the DBC at start-up.

cantools is the DBC model and the reference; its generic encoder costs ~5-15 us a frame, too
much for two frames per millisecond in Python.  So each message gets a pair of functions
*generated* from its DBC layout (bit positions, scaling, ranges: nothing is typed in twice),
compiled once, that pack to and unpack from one 64-bit integer.  Encoding clamps every value
to its DBC range (NaN -> 0) and fills the E2E CRC; decoding checks the length and the CRC and
writes physical values into a caller-owned list.  Alive counters are checked by ``Receiver``.

Conventions read from the DBC: a signal named ``*_CRC`` (8 bits at bit 0) is the CRC, one
named ``*_Counter`` (4 bits) the alive counter, and the message attribute ``E2EDataID`` the
data ID.  All signals are little-endian (Intel); the codec refuses anything else.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import cantools
import cantools.database

from uwarm_common.data_files import data_path
from uwarm_common.e2e import crc8_after, crc8_table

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


class DbcError(ValueError):
    """The DBC does not provide what the codec or a node needs."""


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


EncodeFn = Callable[[Sequence[float], bytearray], None]
DecodeFn = Callable[[bytes | bytearray, list[float]], int]


class MessageCodec:
    """Pack/unpack of one DBC message.  ``values`` are in ``signal_names`` order."""

    def __init__(self, message: cantools.database.Message) -> None:
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.cycle_time_ms: int | None = message.cycle_time
        layouts = []
        crc: SignalLayout | None = None
        for sig in message.signals:
            if sig.byte_order != "little_endian" or sig.is_float or sig.is_multiplexer:
                raise DbcError(f"{message.name}.{sig.name}: only little-endian integer "
                               "signals are supported")
            if sig.minimum is None or sig.maximum is None:
                raise DbcError(f"{message.name}.{sig.name}: needs a [min|max] range")
            layout = SignalLayout(sig.name, sig.start, sig.length, sig.is_signed,
                                  float(sig.scale), float(sig.offset), float(sig.minimum),
                                  float(sig.maximum), sig.unit or "")
            if sig.name.endswith("_CRC"):
                if sig.start != 0 or sig.length != 8:
                    raise DbcError(f"{message.name}.{sig.name}: the CRC must be byte 0")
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
        attrs = message.dbc.attributes if message.dbc is not None else {}
        if "E2EDataID" not in attrs:
            raise DbcError(f"{message.name}: no E2EDataID attribute")
        self.data_id: int = int(attrs["E2EDataID"].value)
        self.encode: EncodeFn
        self.decode: DecodeFn
        self.encode, self.decode = _compile(self)

    def index(self, signal_name: str) -> int:
        try:
            return self.signal_names.index(signal_name)
        except ValueError:
            raise DbcError(f"{self.name} has no signal {signal_name!r}; "
                           f"it has {', '.join(self.signal_names)}") from None

    def indices(self, *signal_names: str) -> tuple[int, ...]:
        """Positions of several signals in the value list, looked up once at configure time."""
        return tuple(self.index(n) for n in signal_names)

    def signal(self, signal_name: str) -> SignalLayout:
        return self.signals[self.index(signal_name)]


def _compile(codec: MessageCodec) -> tuple[EncodeFn, DecodeFn]:
    """Generate straight-line Python for this layout and compile it once."""
    n = codec.length
    enc = ["def encode(v, out):", "    x = 0"]
    dec = [
        "def decode(data, out):",
        f"    if len(data) != {n}:",
        "        return BAD_DLC",
        "    c = CRC0",
        "    for b in data[1:]:",
        "        c = TABLE[c ^ b]",
        "    if (c ^ 0xFF) != data[0]:",
        "        return BAD_CRC",
        "    x = int.from_bytes(data, 'little')",
    ]
    for i, s in enumerate(codec.signals):
        enc += [
            f"    p = v[{i}]",
            "    if p != p:",
            "        p = 0.0",  # NaN never reaches the wire
            f"    p = {s.minimum!r} if p < {s.minimum!r} else ({s.maximum!r} if p > {s.maximum!r}"
            " else p)",
            f"    x |= (round((p - {s.offset!r}) / {s.scale!r}) & {s.mask}) << {s.start}",
        ]
        dec.append(f"    r = (x >> {s.start}) & {s.mask}")
        if s.signed:
            dec += [f"    if r >= {1 << (s.length - 1)}:", f"        r -= {1 << s.length}"]
        dec.append(f"    out[{i}] = r * {s.scale!r} + {s.offset!r}")
    enc += [
        f"    b = x.to_bytes({n}, 'little')",
        "    c = CRC0",
        "    for i in b[1:]:",
        "        c = TABLE[c ^ i]",
        "    out[:] = b",
        "    out[0] = c ^ 0xFF",
    ]
    dec.append("    return OK")
    namespace: dict[str, object] = {
        "TABLE": crc8_table(),
        "CRC0": crc8_after(codec.data_id.to_bytes(2, "little")),
        "BAD_DLC": int(Status.BAD_DLC),
        "BAD_CRC": int(Status.BAD_CRC),
        "OK": int(Status.OK),
    }
    source = "\n".join(enc) + "\n\n" + "\n".join(dec) + "\n"
    exec(compile(source, f"<codec {codec.name}>", "exec"), namespace)  # noqa: S102
    return namespace["encode"], namespace["decode"]  # type: ignore[return-value]


class Transmitter:
    """One outgoing stream: fills the alive counter, owns the frame buffer."""

    def __init__(self, codec: MessageCodec) -> None:
        self.codec = codec
        self.values: list[float] = [0.0] * len(codec.signals)
        self.buffer = bytearray(codec.length)
        self.counter = 0

    def pack(self) -> bytearray:
        """Encode ``self.values`` (the counter slot is overwritten) into ``self.buffer``."""
        self.values[self.codec.counter_index] = self.counter
        self.codec.encode(self.values, self.buffer)
        self.counter = (self.counter + 1) & 0xF
        return self.buffer


class Receiver:
    """One incoming stream: length, CRC, then the alive counter (E2E profile 1 style).

    A counter step of 1 is fresh; 2..max_delta is accepted with the missing frames counted as
    lost; 0 is a repeat (STALE); anything larger is a COUNTER_JUMP, after which the receiver
    resynchronises on the next frame.  ``values`` is only overwritten by accepted frames.
    """

    def __init__(self, codec: MessageCodec, max_delta: int = 3,
                 resync_after_ns: int = 0) -> None:
        if not 1 <= max_delta <= 14:
            raise ValueError("max_delta must be in 1..14")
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

    def accept(self, data: bytes | bytearray, now_ns: int = 0) -> Status:
        if self.resync_after_ns and now_ns - self._last_accept_ns > self.resync_after_ns:
            self.last_counter = -1
        scratch = self._scratch
        status = self.codec.decode(data, scratch)
        if status == 0:
            counter = int(scratch[self.codec.counter_index])
            if self.last_counter >= 0:
                delta = (counter - self.last_counter) & 0xF
                if delta == 0:
                    status = Status.STALE
                elif delta > self.max_delta:
                    status = Status.COUNTER_JUMP
                else:
                    self.lost += delta - 1
            if status != Status.STALE:
                self.last_counter = counter  # a jump resynchronises
        if status == 0:
            self._scratch, self.values = self.values, scratch
            self.accepted += 1
            self._last_accept_ns = now_ns
            return Status.OK
        self.rejected[status] += 1
        return Status(status)

    def reset(self) -> None:
        self.last_counter = -1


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
    dbc = Path(path) if path is not None else DBC_PATH
    try:
        database = cantools.database.load_file(str(dbc), strict=True)
    except FileNotFoundError:
        raise DbcError(f"DBC file not found: {dbc}") from None
    except Exception as exc:  # cantools raises several types for a bad file
        raise DbcError(f"{dbc}: cannot load DBC: {exc}") from exc
    if not isinstance(database, cantools.database.Database):
        raise DbcError(f"{dbc}: not a CAN database")
    try:
        return Codec(database, dbc)
    except DbcError as exc:
        raise DbcError(f"{dbc}: {exc}") from None


def counts_to_rad(counts: float, counts_per_rev: int) -> float:
    return counts * (2.0 * math.pi / counts_per_rev)
