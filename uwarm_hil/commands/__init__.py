"""One module per ``uwarm-hil`` subcommand: its parser and a thin ``main`` over the library
rooms beside this one (cantools' ``subparsers/`` is the model).

Standard library only: ``uwarm-hil`` reads the table below before it knows which command's
module to import (the others pull in numpy, numba or matplotlib)."""

from __future__ import annotations

import argparse
import types

from uwarm_common.cli_base import add_version

# command -> the line `uwarm-hil --help` shows for it, which is also its own parser's help;
# its module is commands.<command> ("-" as "_")
SUMMARIES: dict[str, str] = {
    "run": "run the HIL pair (plant + controller) and log everything",
    "paper": "reproduce the paper's SMC vs SM-PIDFC comparison",
    "pareto": "sweep gains: tracking error vs chattering per law",
    "compare": "tune every law the same way, compare off-design",
    "campaign": "Monte Carlo robustness campaign over drawn scenarios",
    "report": "HTML report of a run folder (HIL, lockstep or paper)",
    "monitor": "browser console for a running rig: live plots and the operator panel",
    "export": "a run's bus decoded to CSV, MF4 (asammdf) or MCAP",
    "replay": "rebuild a run from its bus.log (and re-run a law on it)",
    "operator": "send an OPERATOR_COMMAND (enable, estop, law, ...)",
    "keygen": "write a new AES-128 key file (mode 600) for operator commands or secured "
              "frames",
    "busload": "worst-case bus load and bit budget of the DBC",
    "bustest": "two-process frame exchange: losses and latency",
    "inject": "a misbehaving node: babble, unknown IDs, random frames",
    "isolated": "run a command inside an isolated loopback namespace",
    "example-config": "print an example controller or plant TOML",
    "doctor": "measure this host's real-time latency and say what a run can expect and what "
              "to change",
    "results": "regenerate (or --check) RESULTS.md's key numbers",
    "a2l": "print the A2L of the controller's XCP slave (controller --xcp)",
    "xcp": "read or calibrate the controller over XCP (pyxcp)",
}

# command: (its module in uwarm_hil, its summary)
COMMANDS: dict[str, tuple[str, str]] = {
    name: (f"commands.{name.replace('-', '_')}", summary) for name, summary in SUMMARIES.items()}


def add_command(sub: argparse._SubParsersAction, name: str,
                module: types.ModuleType) -> argparse.ArgumentParser:
    """A command's parser from its module: its summary from the table, the module's
    DESCRIPTION (default: its docstring, printed as written unless RAW_DESCRIPTION is False),
    --version, the module's ``add_arguments`` and its ``main`` as what it runs."""
    p: argparse.ArgumentParser = sub.add_parser(
        name, help=SUMMARIES[name], description=getattr(module, "DESCRIPTION", module.__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter
        if getattr(module, "RAW_DESCRIPTION", True) else argparse.HelpFormatter)
    add_version(p)
    module.add_arguments(p)
    p.set_defaults(func=module.main)
    return p
