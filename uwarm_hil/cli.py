"""``uwarm-hil``: the launcher and the experiments, one subcommand per module."""

from __future__ import annotations

import argparse
import importlib
import sys

# One module per subcommand, of the same name.  Only the chosen one is imported: the
# plotting ones pull in matplotlib, which costs seconds a call (tens under an emulator)
# that `uwarm-hil operator estop` must not pay.
SUBCOMMANDS = ("run", "paper", "pareto", "report", "replay", "operator", "busload", "bustest",
               "inject", "isolated")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uwarm-hil",
        description="Underwater-arm SM-PIDFC hardware-in-the-loop: run the controller against "
                    "the emulated arm over CAN, reproduce the paper, inspect the bus.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMANDS:
        if only in (None, name):
            importlib.import_module(f"uwarm_hil.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # the top-level parser has no options taking a value: the first word is the subcommand
    first = next((a for a in argv if not a.startswith("-")), None)
    args = build_parser(first if first in SUBCOMMANDS else None).parse_args(argv)
    code: int = args.func(args)
    return code


if __name__ == "__main__":
    sys.exit(main())
