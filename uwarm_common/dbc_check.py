"""The DBC is validated, not trusted: every layout rule the codec relies on, checked at load.

A DBC can be syntactically valid (cantools strict loads it) and still be wrong for a codec that
packs into fixed bit fields: a physical range wider than the field wraps (TorqueCmd_Joint1 at
scale 0.001 with [-60|60] needs 17 bits, so +33 N m became -32.5 N m on the wire), a signal
beyond the DLC is silently cut, two signals on the same bits corrupt each other.  Each rule
raises ``DbcError("MESSAGE.Signal: reason")``, one line.

Two rules catch a DBC that is consistent but not what its author meant.  A range end must lie
on the scale grid (``offset + k * scale``): an end between two raw values is a typo, and the
codec's clamp would land on a neighbour of it.  A negative scale flips the physical sign on
the wire (a run with one went unstable), so it is refused unless the DBC says the sign is
intended, with the signal attribute ``NegativeScaleIntended`` = 1::

    BA_DEF_ SG_ "NegativeScaleIntended" INT 0 1;
    BA_DEF_DEF_ "NegativeScaleIntended" 0;
    BA_ "NegativeScaleIntended" SG_ 256 TorqueCmd_Joint1 1;
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import cantools.database

# CAN FD data lengths (ISO 11898-1:2015); classic frames are 0..8
FD_LENGTHS = frozenset((12, 16, 20, 24, 32, 48, 64))
NEGATIVE_SCALE_INTENDED = "NegativeScaleIntended"


class DbcError(ValueError):
    """The DBC does not provide what the codec or a node needs."""


def raw_limits(length: int, signed: bool) -> tuple[int, int]:
    if signed:
        return -(1 << (length - 1)), (1 << (length - 1)) - 1
    return 0, (1 << length) - 1


def raw_of(physical: float, scale: float, offset: float) -> int:
    """The raw value the codec's encoder writes for ``physical`` (Python's round, as encode)."""
    return round((physical - offset) / scale)


def check_signal(where: str, sig: cantools.database.Signal, dlc: int) -> None:
    if sig.byte_order != "little_endian" or sig.is_float or sig.is_multiplexer \
            or sig.multiplexer_ids:
        raise DbcError(f"{where}: only little-endian integer signals are supported")
    if sig.length < 1:
        raise DbcError(f"{where}: length {sig.length} bits")
    if sig.start < 0 or sig.start + sig.length > 8 * dlc:
        raise DbcError(f"{where}: bits {sig.start}..{sig.start + sig.length - 1} lie outside "
                       f"the {dlc}-byte frame")
    scale, offset = float(sig.scale), float(sig.offset)
    if scale == 0 or not math.isfinite(scale) or not math.isfinite(offset):
        raise DbcError(f"{where}: scale {sig.scale} / offset {sig.offset} unusable")
    if scale < 0 and not _attribute(sig, NEGATIVE_SCALE_INTENDED):
        raise DbcError(f"{where}: negative scale {sig.scale} flips the sign on the wire; if "
                       f"that is intended, say so with the signal attribute "
                       f"{NEGATIVE_SCALE_INTENDED} = 1")
    if sig.minimum is None or sig.maximum is None:
        raise DbcError(f"{where}: needs a [min|max] range")
    lo, hi = float(sig.minimum), float(sig.maximum)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise DbcError(f"{where}: range [{sig.minimum}|{sig.maximum}] unusable")
    raw_lo, raw_hi = raw_limits(sig.length, sig.is_signed)
    for end in (lo, hi):
        raw = raw_of(end, scale, offset)
        if not raw_lo <= raw <= raw_hi:
            kind = "signed" if sig.is_signed else "unsigned"
            raise DbcError(f"{where}: range [{sig.minimum}|{sig.maximum}] at scale {sig.scale} "
                           f"offset {sig.offset} needs raw {raw}, outside the {sig.length}-bit "
                           f"{kind} field [{raw_lo}..{raw_hi}] (it would wrap)")
        back = raw * scale + offset
        slack = abs(scale) * 1e-6  # a millionth of an LSB, cantools' own tolerance
        if abs(back - end) > slack:
            raise DbcError(f"{where}: range end {end} is not on the scale grid (offset + k x "
                           f"{sig.scale}): the nearest raw value {raw} decodes to {back:.10g}")
    for value in (sig.choices or {}):
        if not raw_lo <= int(value) <= raw_hi:
            raise DbcError(f"{where}: value table entry {int(value)} does not fit "
                           f"{sig.length} bits")


def _attribute(sig: cantools.database.Signal, name: str) -> int:
    attrs = sig.dbc.attributes if sig.dbc is not None else {}
    try:
        return int(attrs[name].value) if name in attrs else 0
    except (TypeError, ValueError):
        return 0


def check_message(message: cantools.database.Message) -> None:
    """Field-level rules of one message (E2E conventions are checked by the codec)."""
    name, dlc = message.name, message.length
    limit = 1 << 29 if message.is_extended_frame else 1 << 11
    if not 0 <= message.frame_id < limit:
        raise DbcError(f"{name}: frame ID {message.frame_id:#x} does not fit "
                       f"{'29' if message.is_extended_frame else '11'} bits")
    if message.is_fd:
        if not (0 <= dlc <= 8 or dlc in FD_LENGTHS):
            raise DbcError(f"{name}: {dlc} bytes is not a CAN FD length")
    elif not 1 <= dlc <= 8:
        raise DbcError(f"{name}: a classic CAN frame has 1..8 data bytes, not {dlc} "
                       "(declare it CAN FD with VFrameFormat)")
    used = 0
    owner: dict[int, str] = {}
    for sig in message.signals:
        where = f"{name}.{sig.name}"
        check_signal(where, sig, dlc)
        bits = ((1 << sig.length) - 1) << sig.start
        if used & bits:
            other = next(owner[b] for b in range(sig.start, sig.start + sig.length) if b in owner)
            raise DbcError(f"{where}: overlaps {other}")
        used |= bits
        owner.update({b: sig.name for b in range(sig.start, sig.start + sig.length)})


def check_unique_data_ids(items: Iterable[tuple[str, int]]) -> None:
    seen: dict[int, str] = {}
    for name, data_id in items:
        if not 0 <= data_id <= 0xFFFF:
            raise DbcError(f"{name}: E2EDataID {data_id} does not fit 16 bits")
        if data_id in seen:
            raise DbcError(f"{name}: E2EDataID {data_id} is also {seen[data_id]}'s")
        seen[data_id] = name


def check_limit_inside(where: str, low: float, high: float, minimum: float, maximum: float,
                       what: str) -> None:
    """A node's clamp (e.g. +-tau_max) must lie inside the DBC range that carries it."""
    if not (minimum <= low <= high <= maximum):
        raise DbcError(f"{where}: {what} [{low}|{high}] exceeds the DBC range "
                       f"[{minimum}|{maximum}]")
