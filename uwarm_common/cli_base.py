"""What a console script needs before it knows its subcommand: the version, a parser whose
mistakes are one line.  Standard library only, so `--version` and `--help` start at once
(cli_support, which opens buses, imports python-can)."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from typing import NoReturn

EXIT_CONFIG = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT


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


class _VersionAction(argparse.Action):
    """``--version``: the installed version, looked up only when asked (importlib.metadata
    costs ~0.1 s of every start under load, which `operator estop` must not pay)."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings, dest, 0, default=default,
                         help=help or "show program's version number and exit")

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        print(f"{parser.prog} {version()}")
        parser.exit()


def add_version(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--version", action=_VersionAction)


def quiet_python_can() -> None:
    """python-can logs a warning per absent vendor library at import; our errors say it."""
    logging.getLogger("can").setLevel(logging.ERROR)


def guarded_main(prog: str, module: str) -> int:
    """A console script: ``module``'s main, imported inside a Ctrl-C guard.  Until a node
    installs its own signal handling, python imports numpy and compiles the DBC (seconds
    under load): Ctrl-C then is one line and exit 130, not a traceback."""
    try:
        return int(importlib.import_module(module).main() or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
