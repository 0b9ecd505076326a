"""``uwarm-hil``: the launcher and the experiments, one subcommand per module."""

from __future__ import annotations

import argparse
import importlib
import sys

from uwarm_common.cli_base import EXIT_INTERRUPTED, OneLineParser, add_version, quiet_python_can
from uwarm_hil.commands import COMMANDS, add_command


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser, with the full parser of ``only`` (every command's when None: tests and
    the docs) and a one-line placeholder for each other command.  Only the chosen command's
    module is imported: the others pull in numpy, numba or matplotlib, which cost seconds a
    call under load that `uwarm-hil --version` or `operator estop` must not pay."""
    parser = OneLineParser(
        prog="uwarm-hil",
        description="Underwater-arm SM-PIDFC hardware-in-the-loop: run the controller against "
                    "the emulated arm over CAN, reproduce the paper, inspect the bus.")
    add_version(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, summary) in COMMANDS.items():
        if only in (None, name):
            add_command(sub, name, importlib.import_module(f"uwarm_hil.{module}"))
        else:
            sub.add_parser(name, help=summary, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(sys.argv[1:] if argv is None else argv)
    except KeyboardInterrupt:  # Ctrl-C while importing, parsing or working: no traceback
        print("uwarm-hil: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _main(argv: list[str]) -> int:
    quiet_python_can()
    # the top-level parser has no options taking a value: the first word is the command;
    # none (--version, --help, a mistake) needs no command's module
    first = next((a for a in argv if not a.startswith("-")), None)
    args = build_parser(first if first in COMMANDS else "").parse_args(argv)
    from uwarm_common.codec import DbcError  # imported by every command's module already
    from uwarm_common.config import ConfigError

    try:
        code: int = args.func(args)
    except (ConfigError, DbcError) as exc:  # a bad DBC, config or key file: one line
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":
    sys.exit(main())
