"""``uwarm-hil busload``: the DBC's worst-case bus load and bit budget, printed."""

from __future__ import annotations

import argparse

from uwarm_hil.bus.busload import (
    BITRATES,
    bit_budget,
    bus_load,
    load_at,
    secured_classic_notes,
    xcp_budget_lines,
)

DESCRIPTION = None  # `uwarm-hil busload --help`: the options only


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dbc", help="DBC file (default: dbc/uwarm.dbc; the secured CAN FD "
                                 "profile is dbc/uwarm_fd_secoc.dbc)")
    p.add_argument("--profile", choices=("dbc", "cia402"), default="dbc",
                   help="cia402: SYNC + an RPDO and a TPDO per drive every period")
    p.add_argument("--fd", action="store_true",
                   help="the secured CAN FD profile (dbc/uwarm_fd_secoc.dbc), as the nodes' "
                        "--fd runs it")
    p.add_argument("--secured-classic", action="store_true",
                   help="the secured classic profile (dbc/uwarm_classic_secoc.dbc), as the "
                        "nodes' --secured-classic runs it")
    p.add_argument("--data-bitrate", type=int, default=2_000_000,
                   help="CAN FD data-phase bit rate (default 2000000; FD frames only)")


def main(args: argparse.Namespace) -> int:
    if args.fd and not args.dbc:
        from uwarm_common.secured import FD_DBC_PATH

        args.dbc = str(FD_DBC_PATH)
    if getattr(args, "secured_classic", False) and not args.dbc:
        from uwarm_common.secured import CLASSIC_DBC_PATH

        args.dbc = str(CLASSIC_DBC_PATH)
    rows = bus_load(args.dbc, data_bitrate=args.data_bitrate, profile=args.profile)
    print(f"{'message':22s} {'id':>6s} {'dlc':>3s} {'cycle':>6s} {'bits':>5s} {'bit/s':>9s}")
    for r in rows:
        fd = " FD" if r["fd"] else ""
        print(f"{r['message']:22s} {r['id']:>6s} {r['dlc']:3d} {r['cycle_ms']:4d}ms "
              f"{r['bits']:5d} {r['bits_per_s']:9.0f}{fd}")
    fast = [r for r in rows if r["cycle_ms"] <= 1]
    any_fd = any(r["fd"] for r in rows)
    rate_note = f" (FD data phase {args.data_bitrate // 1000} kbit/s)" if any_fd else ""
    print(f"\n{'bitrate':>10s} {'1 kHz loop':>11s} {'all cyclic':>11s}{rate_note}")
    for rate in BITRATES:
        print(f"{rate // 1000:>6d} kbit {100 * load_at(fast, rate, args.data_bitrate):10.1f}% "
              f"{100 * load_at(rows, rate, args.data_bitrate):10.1f}%")
    print("(worst-case bit stuffing; event-driven frames such as OPERATOR_COMMAND excluded)")
    print(f"\n{'bit budget':22s} {'payload':>7s} {'protect':>7s} {'signals':>7s} {'free':>5s} "
          f"{'counter':>7s}")
    for b in bit_budget(args.dbc):
        print(f"{b['message']:22s} {b['payload_bits']:7d} {b['protection_bits']:7d} "
              f"{b['signal_bits']:7d} {b['free_bits']:5d} {b['counter_bits']:7d}")
    print("(protect = CRC + alive counter (+ freshness + MAC); bound streams add a 16-bit "
          "epoch to the CRC without sending it)")
    for line in secured_classic_notes(args.dbc):
        print(line)
    if args.profile == "dbc":
        for line in xcp_budget_lines(sum(r["bits_per_s"] for r in rows)):
            print(line)
    if any(r["fd"] for r in rows):
        print("(secured CAN FD frames: freshness = the low 32 bits of the sender's microsecond "
              "clock, the high 32 bits covered by the MAC without being sent; MAC = the first "
              "32 bits of AES-128-CMAC)")
    return 0
