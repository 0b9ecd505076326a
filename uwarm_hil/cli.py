"""``uwarm-hil``: the launcher and the experiments, one subcommand per module."""

from __future__ import annotations

import argparse
import sys

from uwarm_common.cli_support import OneLineParser, add_version, quiet_python_can
from uwarm_common.codec import DbcError
from uwarm_common.config import ConfigError
from uwarm_hil import (
    busload,
    bustest,
    campaign,
    compare,
    examples,
    inject,
    isolated,
    operator,
    paper,
    pareto,
    replay,
    report,
    run,
)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="uwarm-hil",
        description="Underwater-arm SM-PIDFC hardware-in-the-loop: run the controller against "
                    "the emulated arm over CAN, reproduce the paper, inspect the bus.")
    add_version(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (run, paper, pareto, compare, campaign, report, replay, operator, busload,
                   bustest, inject, isolated, examples):
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    quiet_python_can()
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except (ConfigError, DbcError) as exc:  # a bad DBC, config or key file: one line
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":
    sys.exit(main())
