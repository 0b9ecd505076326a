"""``uwarm-hil busload``: worst-case bus load of a DBC's cyclic traffic, and its bit budget.

Worst-case bit stuffing for classic CAN (Davis et al. 2007): a frame with n data bytes takes
8n + 47 + floor((34 + 8n - 1) / 4) bits with an 11-bit ID, 8n + 67 + floor((54 + 8n - 1)/4)
with a 29-bit ID (including the 3-bit interframe space).

CAN FD (ISO 11898-1:2015, 11-bit ID), same worst-case rule for dynamic stuffing:
arbitration phase SOF..BRS 17 bits + floor(17/4) stuff bits, and CRC delimiter, ACK, ACK
delimiter, EOF, IFS 13 bits at the nominal rate; ESI + DLC + 8n data bits + floor((5+8n)/4)
stuff bits, the 4-bit stuff count, CRC-17 (n <= 16) or CRC-21, and one fixed stuff bit per 4
bits of stuff count + CRC at the data rate.
"""

from __future__ import annotations

from typing import Any

from uwarm_common.cia402_pdo import PDO_DBC_PATH
from uwarm_common.codec import load_codec
from uwarm_common.plain_codec import load_plain_codec

BITRATES = (125_000, 250_000, 500_000, 1_000_000)
# the status frames the cia402 profile still sends (the others sit on RPDO1 COB-IDs)
CIA402_STATUS_FRAMES = ("CONTROLLER_STATUS", "CONTROLLER_CHALLENGE", "PLANT_CHALLENGE",
                        "CONTROLLER_VERDICT", "PLANT_VERDICT")
LOAD_BUDGET = 0.5  # a bus above half load leaves no room for retries and event traffic


def frame_bits_worst_case(data_bytes: int, extended: bool = False) -> int:
    n = 8 * data_bytes
    if extended:
        return n + 67 + (54 + n - 1) // 4
    return n + 47 + (34 + n - 1) // 4


def fd_frame_bits_worst_case(data_bytes: int) -> tuple[int, int]:
    """(bits at the nominal rate, bits at the data rate) of an 11-bit-ID CAN FD frame."""
    nominal = 17 + 17 // 4 + 13
    crc = 17 if data_bytes <= 16 else 21
    dynamic = 1 + 4 + 8 * data_bytes
    data = dynamic + dynamic // 4 + 4 + crc + -(-(4 + crc) // 4)
    return nominal, data


def bus_load(dbc: str | None = None, fast_only: bool = False,
             data_bitrate: int = 2_000_000, profile: str = "dbc") -> list[dict[str, Any]]:
    """One row per cyclic message; ``load_1mbit`` is its share of a 1 Mbit/s bus (FD frames:
    data phase at ``data_bitrate``; ``profile`` cia402: the PDO DBC, frames without E2E)."""
    codec = load_plain_codec(dbc or PDO_DBC_PATH) if profile == "cia402" else load_codec(dbc)
    sources: list[tuple[Any, Any]] = list(codec.messages.items())
    if profile == "cia402":  # and the project DBC's frames the profile keeps (10 ms each)
        project = load_codec()
        sources += [(n, project[n]) for n in CIA402_STATUS_FRAMES]
    rows = []
    for name, m in sources:
        msg = (codec if name in codec.messages else project).database.get_message_by_name(name)
        cycle = m.cycle_time_ms
        if not cycle:
            continue
        if fast_only and cycle > 1:
            continue
        is_fd = getattr(m, "is_fd", False)  # the CiA 402 PDOs are classic frames
        if is_fd:
            nominal, data = fd_frame_bits_worst_case(m.length)
        else:
            nominal, data = frame_bits_worst_case(m.length, msg.is_extended_frame), 0
        per_s = 1000.0 / cycle
        rows.append({"message": name, "id": hex(m.frame_id), "dlc": m.length, "fd": is_fd,
                     "cycle_ms": cycle, "bits": nominal + data, "nominal_bits": nominal,
                     "data_bits": data, "bits_per_s": (nominal + data) * per_s,
                     "load_1mbit": per_s * (nominal / 1e6 + data / data_bitrate)})
    return rows


def bit_budget(dbc: str | None = None) -> list[dict[str, Any]]:
    """Where each message's payload bits go: protection (CRC, counter, freshness, MAC),
    signals, free."""
    codec = load_codec(dbc)
    rows = []
    for name, m in codec.messages.items():
        protection = 8 + m.counter_width  # CRC byte + alive counter
        for s in m.signals:
            if s.name.endswith(("_Freshness", "_MAC")):
                protection += s.length
        used = 8 + sum(s.length for s in m.signals)
        rows.append({"message": name, "payload_bits": 8 * m.length, "protection_bits":
                     protection, "signal_bits": used - protection, "free_bits":
                     8 * m.length - used, "counter_bits": m.counter_width})
    return rows


def secured_classic_notes(dbc: str | None) -> list[str]:
    """What the secured classic profile's budget means, message by message (none for the
    other profiles)."""
    from uwarm_common.secured import (
        SECURED_MESSAGES,
        SecuredLayout,
        authenticator_of,
        is_mac_stream,
        is_secured_classic,
    )

    codec = load_codec(dbc)
    if not is_secured_classic(codec):
        return []
    lines = []
    for name in SECURED_MESSAGES:
        m = codec[name]
        if is_mac_stream(m):
            layout = SecuredLayout(m)
            lines.append(f"(secured classic {name}: truncated freshness = the {layout.fv_bits}-bit "
                         f"alive counter, MAC = the first {8 * layout.mac_bytes} bits of "
                         "AES-128-CMAC over the 64-bit freshness value; same frame count and "
                         "bus load as the classic profile)")
            continue
        auth = authenticator_of(codec, name)
        if auth is None:
            lines.append(f"(secured classic {name}: not authenticated, freshness-bound E2E "
                         "only: its 64 bits hold no MAC at the encoder's resolution)")
            continue
        layout = SecuredLayout(auth)
        bits = frame_bits_worst_case(auth.length)
        lines.append(f"(secured classic {name}: authenticated by {auth.name}, sent right after "
                     f"it: its {m.counter_width}-bit truncated freshness + the first "
                     f"{8 * layout.mac_bytes} bits of AES-128-CMAC over the 64-bit freshness "
                     f"value and {name}'s bytes; its 64 bits hold no MAC at the encoder's "
                     f"resolution, so one more {auth.length}-byte frame ({bits} bits worst "
                     f"case) per period)")
    return lines


def load_at(rows: list[dict[str, Any]], nominal: int, data_bitrate: int) -> float:
    return sum(1000.0 / r["cycle_ms"] * (r["nominal_bits"] / nominal + r["data_bits"] /
                                          max(data_bitrate, nominal)) for r in rows)


def xcp_budget_lines(cyclic_bits_per_s: float) -> list[str]:
    """XCP's share (``controller --xcp``): what DAQ may add at the slave's budget, in DTOs
    (the frame of one 4-byte signal: PID + 4 bytes) per event; the slave refuses more."""
    from controller.xcp.link import BUS_BITRATE, BUS_BUDGET

    room = BUS_BUDGET * BUS_BITRATE - cyclic_bits_per_s
    dto = frame_bits_worst_case(5)
    return [f"\nXCP (controller --xcp, IDs 0x7E0/0x7E1, the bus's lowest priority): DAQ may "
            f"take the bus to {100 * BUS_BUDGET:.0f} % of {BUS_BITRATE // 1000} kbit/s, "
            f"{room / 1000:.1f} kbit/s beside the cyclic frames",
            f"  one 4-byte signal a DTO ({dto} bits): at most {int(room // (dto * 1000))} "
            f"DTOs per 1 ms event, {int(room // (dto * 100))} per 10 ms event; a DAQ start "
            "beyond that is refused (ERR_DAQ_CONFIG)"]


def required_bitrate(bits_per_s: float, budget: float = LOAD_BUDGET) -> int | None:
    """The lowest standard bit rate that carries ``bits_per_s`` within ``budget``."""
    return next((r for r in BITRATES if bits_per_s <= budget * r), None)


