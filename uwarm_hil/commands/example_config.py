"""``uwarm-hil example-config controller|plant``: print a commented example TOML (the
defaults), to start a config from: ``uwarm-hil example-config plant > plant.toml``."""

from __future__ import annotations

import argparse

from uwarm_common.cli_support import add_version
from uwarm_common.data_files import EXAMPLES, example_config


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("example-config", help="print an example controller or plant TOML",
                       description=__doc__)
    add_version(p)
    p.add_argument("role", choices=sorted(EXAMPLES))
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    print(example_config(args.role), end="")
    return 0
