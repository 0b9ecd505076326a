"""``uwarm-hil``: the launcher and the experiments, one subcommand per module."""

from __future__ import annotations

import argparse
import sys

from uwarm_hil import (
    busload,
    bustest,
    campaign,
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
    parser = argparse.ArgumentParser(
        prog="uwarm-hil",
        description="Underwater-arm SM-PIDFC hardware-in-the-loop: run the controller against "
                    "the emulated arm over CAN, reproduce the paper, inspect the bus.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (run, paper, pareto, campaign, report, replay, operator, busload, bustest,
                   inject, isolated):
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    code: int = args.func(args)
    return code


if __name__ == "__main__":
    sys.exit(main())
