"""Compiled pack/unpack for plain messages: frames without the E2E CRC and alive counter.

CANopen PDOs and SYNC carry neither (the SYNC counter and the heartbeat do that job), so the
E2E codec in ``codec.py`` refuses them.  This is its sibling for such a DBC: the same DBC
model (little-endian integer signals with a range), the same straight-line code generated
from the layout and compiled once, minus the CRC.  A message that has a ``*_CRC`` signal is
refused here, so an E2E message is never read without its check.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import cantools
import cantools.database

from uwarm_common.codec import (
    DbcError,
    SignalIndex,
    SignalLayout,
    Status,
    build_from_dbc,
    compile_pair,
    encode_signal_lines,
    raw_decode_lines,
)

EncodeFn = Callable[[Sequence[float], bytearray], None]
DecodeFn = Callable[[bytes | bytearray, list[float]], int]


class PlainMessageCodec(SignalIndex):
    def __init__(self, message: cantools.database.Message) -> None:
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.cycle_time_ms: int | None = message.cycle_time
        layouts = []
        for sig in message.signals:
            if sig.byte_order != "little_endian" or sig.is_float or sig.is_multiplexer:
                raise DbcError(f"{message.name}.{sig.name}: only little-endian integer "
                               "signals are supported")
            if sig.name.endswith("_CRC"):
                raise DbcError(f"{message.name}: has an E2E CRC signal; use the E2E codec")
            if sig.minimum is None or sig.maximum is None:
                raise DbcError(f"{message.name}.{sig.name}: needs a [min|max] range")
            layouts.append(SignalLayout(sig.name, sig.start, sig.length, sig.is_signed,
                                        float(sig.scale), float(sig.offset),
                                        float(sig.minimum), float(sig.maximum),
                                        sig.unit or ""))
        self.signals: tuple[SignalLayout, ...] = tuple(layouts)
        self.signal_names: tuple[str, ...] = tuple(s.name for s in layouts)
        self.encode: EncodeFn
        self.decode: DecodeFn
        self.encode, self.decode = _compile(self)


def _compile(codec: PlainMessageCodec) -> tuple[EncodeFn, DecodeFn]:
    n = codec.length
    enc = ["def encode(v, out):", "    x = 0"]
    dec = ["def decode(data, out):", f"    if len(data) != {n}:", "        return BAD_DLC",
           "    x = int.from_bytes(data, 'little')"]
    for i, s in enumerate(codec.signals):
        enc += encode_signal_lines(i, s)
        dec += raw_decode_lines(s)
        if s.scale == 1.0 and s.offset == 0.0:
            dec.append(f"    out[{i}] = r")  # integer objects stay integers
        else:
            dec.append(f"    out[{i}] = r * {s.scale!r} + {s.offset!r}")
    enc.append(f"    out[:] = x.to_bytes({n}, 'little')")
    dec.append("    return OK")
    namespace: dict[str, object] = {"BAD_DLC": int(Status.BAD_DLC), "OK": int(Status.OK)}
    return compile_pair(enc, dec, f"<plain codec {codec.name}>",  # type: ignore[return-value]
                        namespace)


class PlainCodec:
    def __init__(self, database: cantools.database.Database, path: Path | None = None) -> None:
        self.database = database
        self.path = path
        self.messages = {m.name: PlainMessageCodec(m) for m in database.messages}
        self.by_id = {c.frame_id: c for c in self.messages.values()}

    def __getitem__(self, name: str) -> PlainMessageCodec:
        try:
            return self.messages[name]
        except KeyError:
            raise DbcError(f"the DBC ({self.path}) has no message {name!r}") from None


def load_plain_codec(path: str | Path) -> PlainCodec:
    return build_from_dbc(Path(path), PlainCodec)
