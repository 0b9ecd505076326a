"""``uwarm-hil busload``: worst-case bus load of a DBC's cyclic traffic.

Worst-case bit stuffing for classic CAN (Davis et al. 2007): a frame with n data bytes takes
8n + 47 + floor((34 + 8n - 1) / 4) bits with an 11-bit ID, 8n + 67 + floor((54 + 8n - 1)/4)
with a 29-bit ID (including the 3-bit interframe space).
"""

from __future__ import annotations

import argparse
from typing import Any

from uwarm_common.cia402_pdo import PDO_DBC_PATH
from uwarm_common.codec import load_codec
from uwarm_common.plain_codec import load_plain_codec

BITRATES = (125_000, 250_000, 500_000, 1_000_000)
LOAD_BUDGET = 0.5  # a bus above half load leaves no room for retries and event traffic


def frame_bits_worst_case(data_bytes: int, extended: bool = False) -> int:
    n = 8 * data_bytes
    if extended:
        return n + 67 + (54 + n - 1) // 4
    return n + 47 + (34 + n - 1) // 4


def bus_load(dbc: str | None = None, fast_only: bool = False, profile: str = "dbc"
             ) -> list[dict[str, Any]]:
    """Cyclic frames of the DBC (``profile`` cia402: of the PDO DBC, frames without E2E)."""
    codec = load_plain_codec(dbc or PDO_DBC_PATH) if profile == "cia402" else load_codec(dbc)
    rows = []
    for name, m in codec.messages.items():
        msg = codec.database.get_message_by_name(name)
        cycle = m.cycle_time_ms
        if not cycle:
            continue
        if fast_only and cycle > 1:
            continue
        bits = frame_bits_worst_case(m.length, msg.is_extended_frame)
        rows.append({"message": name, "id": hex(m.frame_id), "dlc": m.length,
                     "cycle_ms": cycle, "bits": bits, "bits_per_s": bits * 1000.0 / cycle})
    return rows


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("busload", help="worst-case bus load of the DBC's cyclic frames")
    p.add_argument("--dbc", help="DBC file (default: dbc/uwarm.dbc, or for cia402 "
                   "dbc/uwarm_cia402_pdo.dbc)")
    p.add_argument("--profile", choices=("dbc", "cia402"), default="dbc",
                   help="cia402: SYNC + an RPDO and a TPDO per drive every period")
    p.set_defaults(func=main)


def required_bitrate(bits_per_s: float, budget: float = LOAD_BUDGET) -> int | None:
    """The lowest standard bit rate that carries ``bits_per_s`` within ``budget``."""
    return next((r for r in BITRATES if bits_per_s <= budget * r), None)


def main(args: argparse.Namespace) -> int:
    rows = bus_load(args.dbc, profile=args.profile)
    print(f"{'message':22s} {'id':>6s} {'dlc':>3s} {'cycle':>6s} {'bits':>5s} {'bit/s':>9s}")
    for r in rows:
        print(f"{r['message']:22s} {r['id']:>6s} {r['dlc']:3d} {r['cycle_ms']:4d}ms "
              f"{r['bits']:5d} {r['bits_per_s']:9.0f}")
    fast = sum(r["bits_per_s"] for r in rows if r["cycle_ms"] <= 1)
    total = sum(r["bits_per_s"] for r in rows)
    print(f"\n{'bitrate':>10s} {'1 kHz loop':>11s} {'all cyclic':>11s}")
    for rate in BITRATES:
        print(f"{rate // 1000:>6d} kbit {100 * fast / rate:10.1f}% {100 * total / rate:10.1f}%")
    fits, comfortable = required_bitrate(fast, 1.0), required_bitrate(fast)
    print(f"1 kHz loop: {fast / 1000:.1f} kbit/s worst case; it fits at "
          + (f"{fits // 1000} kbit/s ({100 * fast / fits:.1f} % load)" if fits else
             "no classic CAN bit rate")
          + f"; under {100 * LOAD_BUDGET:.0f} % load: "
          + (f"{comfortable // 1000} kbit/s" if comfortable else "none (fewer or shorter "
             "PDOs, a lower rate, or CAN FD)"))
    print("(worst-case bit stuffing; event-driven frames such as OPERATOR_COMMAND excluded)")
    return 0
