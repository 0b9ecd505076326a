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

from uwarm_common.codec import DbcError, SignalLayout, Status

EncodeFn = Callable[[Sequence[float], bytearray], None]
DecodeFn = Callable[[bytes | bytearray, list[float]], int]


class PlainMessageCodec:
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

    def index(self, signal_name: str) -> int:
        try:
            return self.signal_names.index(signal_name)
        except ValueError:
            raise DbcError(f"{self.name} has no signal {signal_name!r}; "
                           f"it has {', '.join(self.signal_names)}") from None

    def indices(self, *signal_names: str) -> tuple[int, ...]:
        return tuple(self.index(n) for n in signal_names)


def _compile(codec: PlainMessageCodec) -> tuple[EncodeFn, DecodeFn]:
    n = codec.length
    enc = ["def encode(v, out):", "    x = 0"]
    dec = ["def decode(data, out):", f"    if len(data) != {n}:", "        return BAD_DLC",
           "    x = int.from_bytes(data, 'little')"]
    for i, s in enumerate(codec.signals):
        enc += [
            f"    p = v[{i}]",
            "    if p != p:",
            "        p = 0.0",
            f"    p = {s.minimum!r} if p < {s.minimum!r} else ({s.maximum!r} if p > {s.maximum!r}"
            " else p)",
            f"    x |= (round((p - {s.offset!r}) / {s.scale!r}) & {s.mask}) << {s.start}",
        ]
        dec.append(f"    r = (x >> {s.start}) & {s.mask}")
        if s.signed:
            dec += [f"    if r >= {1 << (s.length - 1)}:", f"        r -= {1 << s.length}"]
        if s.scale == 1.0 and s.offset == 0.0:
            dec.append(f"    out[{i}] = r")  # integer objects stay integers
        else:
            dec.append(f"    out[{i}] = r * {s.scale!r} + {s.offset!r}")
    enc.append(f"    out[:] = x.to_bytes({n}, 'little')")
    dec.append("    return OK")
    namespace: dict[str, object] = {"BAD_DLC": int(Status.BAD_DLC), "OK": int(Status.OK)}
    source = "\n".join(enc) + "\n\n" + "\n".join(dec) + "\n"
    exec(compile(source, f"<plain codec {codec.name}>", "exec"), namespace)  # noqa: S102
    return namespace["encode"], namespace["decode"]  # type: ignore[return-value]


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
    dbc = Path(path)
    try:
        database = cantools.database.load_file(str(dbc), strict=True)
    except FileNotFoundError:
        raise DbcError(f"DBC file not found: {dbc}") from None
    except Exception as exc:  # cantools raises several types for a bad file
        raise DbcError(f"{dbc}: cannot load DBC: {exc}") from exc
    if not isinstance(database, cantools.database.Database):
        raise DbcError(f"{dbc}: not a CAN database")
    try:
        return PlainCodec(database, dbc)
    except DbcError as exc:
        raise DbcError(f"{dbc}: {exc}") from None
