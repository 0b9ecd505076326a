"""``uwarm-hil example-config controller|plant``: print a commented example TOML (the
defaults), to start a config from: ``uwarm-hil example-config plant > plant.toml``."""

from __future__ import annotations

import argparse

from uwarm_common.data_files import EXAMPLES, example_config

RAW_DESCRIPTION = False  # --help re-wraps the description (argparse's default formatter)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("role", choices=sorted(EXAMPLES))


def main(args: argparse.Namespace) -> int:
    print(example_config(args.role), end="")
    return 0
