"""`uwarm-hil` imports only the command it runs (issue 26): `--version`, `--help` and
`operator` start without numpy, numba or matplotlib, which cost seconds under load."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.unprivileged import AS_NOBODY, skip_unless_nobody_can_run_the_cli
from uwarm_hil.cli import COMMANDS, build_parser

HEAVY = {"numpy", "numba", "matplotlib", "scipy", "skfuzzy", "distributed", "pandas"}


def _imported(*argv: str, codes: tuple[int, ...] = (0,)) -> set[str]:
    """The top-level packages `uwarm-hil ARGV` imports (python -X importtime)."""
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "uwarm_hil.cli", *argv],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode in codes, r.stderr[-2000:]
    names = [line.rsplit("|", 1)[-1].strip() for line in r.stderr.splitlines()
             if line.startswith("import time:") and "|" in line]
    assert "uwarm_common.cli_base" in names  # a guard against parsing nothing
    return {n.split(".")[0] for n in names}


@pytest.mark.parametrize("argv", [["--version"], ["--help"]])
def test_version_and_help_import_no_command_and_no_bus_library(argv) -> None:
    imported = _imported(*argv)
    assert not imported & (HEAVY | {"can", "cantools", "cryptography"}), imported


@pytest.mark.parametrize("argv", [["operator", "--help"],
                                  ["operator", "estop", "-i", "virtual", "--timeout", "0"]])
def test_operator_starts_without_numpy_numba_or_matplotlib(argv) -> None:
    imported = _imported(*argv, codes=(0, 1))  # 1: the estop, nobody on the bus to confirm it
    assert "can" in imported and not imported & HEAVY, imported & HEAVY


def test_the_listed_help_is_each_command_s_own() -> None:
    full = build_parser()  # every command's module and parser
    sub = next(a for a in full._actions if a.dest == "command")
    own = {a.dest: a.help for a in sub._choices_actions}
    assert own == {name: summary for name, (_, summary) in COMMANDS.items()}


def test_operator_s_law_ids_are_the_registry_s() -> None:
    from controller.laws import registry
    from uwarm_common.law_ids import LAW_WIRE_IDS

    assert {e.name: e.wire_id for e in registry().values()} == LAW_WIRE_IDS


def test_campaign_starts_where_numba_has_no_writable_cache(tmp_path) -> None:
    """A user who cannot write the installed package nor has a home: numba's on-disk cache
    has nowhere to go (once a traceback from every command that imports the batch code)."""
    import os

    skip_unless_nobody_can_run_the_cli()
    env = {**os.environ, "HOME": "/nonexistent"}
    r = subprocess.run([*AS_NOBODY, sys.executable, "-m", "uwarm_hil.cli", "campaign",
                        "--version"],
                       capture_output=True, text=True, timeout=300, env=env, cwd="/")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
