"""What a console script needs before it knows its subcommand: the version, a parser whose
mistakes are one line.  Standard library only, so `--version` and `--help` start at once
(cli_support, which opens buses, imports python-can)."""

from __future__ import annotations

import argparse
import logging
from typing import NoReturn

EXIT_CONFIG = 2


def version() -> str:
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version("uwarm-hil")
    except PackageNotFoundError:
        return "unknown (not installed)"


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one line (and still exit 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_CONFIG, f"{self.prog}: error: {message} (see --help)\n")


def add_version(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")


def quiet_python_can() -> None:
    """python-can logs a warning per absent vendor library at import; our errors say it."""
    logging.getLogger("can").setLevel(logging.ERROR)
