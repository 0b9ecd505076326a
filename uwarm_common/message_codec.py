"""One DBC message compiled to a pair of functions: pack to and unpack from one 64-bit integer.

cantools is the DBC model and the reference; its generic encoder costs ~5-15 us a frame, too
much for two frames per millisecond in Python.  So each message gets a pair of functions
*generated* from its DBC layout (bit positions, scaling, ranges: nothing is typed in twice),
compiled once.  Encoding clamps every value to its DBC range (NaN -> 0) and fills the E2E
CRC; decoding checks the length and the CRC and writes physical values into a caller-owned
list.  Alive counters and freshness are the streams' business (``transmitter``,
``receiver``).

Conventions read from the DBC: a signal named ``*_CRC`` (8 bits at bit 0) is the CRC, one
named ``*_Counter`` the alive counter (its width, hence the counter modulus, comes from the
DBC), and the message attribute ``E2EDataID`` the data ID.  All signals are little-endian
(Intel); every layout rule is checked at load (``dbc_check``) and a DBC that breaks one is
refused.  Decoding rejects a raw value outside the signal's DBC range (OUT_OF_RANGE).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

import cantools.database

from uwarm_common.dbc_check import DbcError, check_limit_inside, check_message, raw_limits, raw_of
from uwarm_common.e2e import crc8_after, crc8_table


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


