"""The DBC as compiled codecs: ``Codec`` (every message of a DBC, by name and by frame ID) and
``load_codec``; the front door for the stream classes too.

Where to look: one message's pack/unpack and the DBC conventions (``*_CRC``, ``*_Counter``,
``E2EDataID``) in ``message_codec``; an outgoing stream (alive counter, freshness value) in
``transmitter``; an incoming stream (counter check, ``Status``) in ``receiver``, and a bound
stream's freshness and epoch rules in ``freshness``.  All of them are importable from here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import cantools
import cantools.database

from uwarm_common.data_files import data_path
from uwarm_common.dbc_check import DbcError, check_unique_data_ids
from uwarm_common.message_codec import (
    DecodeFn,
    EncodeFn,
    MessageCodec,
    SignalIndex,
    SignalLayout,
    Status,
    compile_pair,
    encode_signal_lines,
    raw_decode_lines,
)
from uwarm_common.streams import Receiver, Transmitter, new_freshness

__all__ = ["DBC_PATH", "Codec", "DbcError", "DecodeFn", "EncodeFn", "MessageCodec", "Receiver",
           "SignalIndex", "SignalLayout", "Status", "Transmitter", "compile_pair",
           "counts_to_rad", "encode_signal_lines", "load_codec", "new_freshness",
           "raw_decode_lines"]

DBC_PATH = data_path("uwarm.dbc")  # package data; in the repo a symlink to dbc/uwarm.dbc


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



def counts_to_rad(counts: float, counts_per_rev: int) -> float:
    return counts * (2.0 * math.pi / counts_per_rev)
