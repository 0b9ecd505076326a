"""``uwarm-hil``: the launcher and the experiments, one subcommand per module."""

from __future__ import annotations

import argparse
import importlib
import sys

from uwarm_common.cli_base import EXIT_INTERRUPTED, OneLineParser, add_version, quiet_python_can

# command: (its module in uwarm_hil, the line `uwarm-hil --help` shows for it: the same as the
# module's own parser says, tests/unit/test_startup.py checks).  Only the chosen command's
# module is imported: the others pull in numpy, numba or matplotlib, which cost seconds a
# call under load that `uwarm-hil --version` or `operator estop` must not pay.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("commands.run", "run the HIL pair (plant + controller) and log everything"),
    "paper": ("commands.paper", "reproduce the paper's SMC vs SM-PIDFC comparison"),
    "pareto": ("commands.pareto", "sweep gains: tracking error vs chattering per law"),
    "compare": ("commands.compare", "tune every law the same way, compare off-design"),
    "campaign": ("commands.campaign", "Monte Carlo robustness campaign over drawn scenarios"),
    "report": ("commands.report", "HTML report of a run folder (HIL, lockstep or paper)"),
    "monitor": ("commands.monitor", "browser console for a running rig: live plots and the "
                                    "operator panel"),
    "export": ("commands.export", "a run's bus decoded to CSV, MF4 (asammdf) or MCAP"),
    "replay": ("commands.replay", "rebuild a run from its bus.log (and re-run a law on it)"),
    "operator": ("commands.operator", "send an OPERATOR_COMMAND (enable, estop, law, ...)"),
    "keygen": ("commands.keygen", "write a new AES-128 key file (mode 600) for operator "
                                  "commands or secured frames"),
    "busload": ("commands.busload", "worst-case bus load and bit budget of the DBC"),
    "bustest": ("commands.bustest", "two-process frame exchange: losses and latency"),
    "inject": ("commands.inject", "a misbehaving node: babble, unknown IDs, random frames"),
    "isolated": ("commands.isolated", "run a command inside an isolated loopback namespace"),
    "example-config": ("commands.example_config", "print an example controller or plant TOML"),
    "doctor": ("commands.doctor", "measure this host's real-time latency and say what a run can "
                              "expect and what to change"),
    "results": ("commands.results", "regenerate (or --check) RESULTS.md's key numbers"),
    "a2l": ("commands.a2l", "print the A2L of the controller's XCP slave (controller --xcp)"),
    "xcp": ("commands.xcp", "read or calibrate the controller over XCP (pyxcp)"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser, with the full parser of ``only`` (every command's when None: tests and
    the docs) and a one-line placeholder for each other command."""
    parser = OneLineParser(
        prog="uwarm-hil",
        description="Underwater-arm SM-PIDFC hardware-in-the-loop: run the controller against "
                    "the emulated arm over CAN, reproduce the paper, inspect the bus.")
    add_version(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, summary) in COMMANDS.items():
        if only in (None, name):
            importlib.import_module(f"uwarm_hil.{module}").add_parser(sub)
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
