"""``uwarm-hil``: the launcher and the experiments, one subcommand per module."""

from __future__ import annotations

import argparse
import importlib
import sys

from uwarm_common.cli_support import OneLineParser, add_version, quiet_python_can
from uwarm_common.codec import DbcError
from uwarm_common.config import ConfigError

# One module per subcommand, of the same name.  Only the chosen one is imported: the
# plotting ones pull in matplotlib, which costs seconds a call (tens under an emulator)
# that `uwarm-hil operator estop` must not pay.
SUBCOMMANDS = ("run", "paper", "pareto", "compare", "campaign", "report", "replay", "operator",
               "busload", "bustest", "inject", "isolated", "examples", "doctor", "results")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="uwarm-hil",
        description="Underwater-arm SM-PIDFC hardware-in-the-loop: run the controller against "
                    "the emulated arm over CAN, reproduce the paper, inspect the bus.")
    add_version(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMANDS:
        if only in (None, name):
            importlib.import_module(f"uwarm_hil.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    quiet_python_can()
    argv = sys.argv[1:] if argv is None else argv
    # the top-level parser has no options taking a value: the first word is the subcommand
    first = next((a for a in argv if not a.startswith("-")), None)
    args = build_parser(first if first in SUBCOMMANDS else None).parse_args(argv)
    try:
        code: int = args.func(args)
    except (ConfigError, DbcError) as exc:  # a bad DBC, config or key file: one line
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":
    sys.exit(main())
