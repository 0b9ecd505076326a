"""``uwarm-hil a2l``: print the A2L of the controller's XCP slave (``controller --xcp``),
generated from the slave's own parameter and measurement tables: ``uwarm-hil a2l >
uwarm.a2l``.  With ``--config`` the limits include that config's start-up values."""

from __future__ import annotations

import argparse
import sys

RAW_DESCRIPTION = False  # --help re-wraps the description (argparse's default formatter)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="the controller's TOML (its start-up values widen the "
                                    "limits that do not hold them)")
    p.add_argument("--xcp-ids", default="0x7E0,0x7E1", metavar="RX,TX",
                   help="the CAN IDs the controller was given (default 0x7E0,0x7E1)")


def main(args: argparse.Namespace) -> int:
    from controller.cli import xcp_ids
    from controller.config import load_controller_config
    from controller.xcp.a2l import a2l_text

    try:
        ids = xcp_ids(args.xcp_ids)
    except argparse.ArgumentTypeError as exc:
        print(f"error: --xcp-ids {exc}", file=sys.stderr)
        return 2
    print(a2l_text(load_controller_config(args.config), ids), end="")
    return 0
