"""The launcher's pre-check: each node's own validation, run before any bus or namespace.

``uwarm-hil run`` must refuse every input a node would refuse, with the node's one line and
exit 2, instead of opening the bus, starting the nodes and reporting a child's exit 1.  So
the pre-check does what each node does before its first frame: parse its command line, build
its config (every key's finite/range table), load its DBC (the layout rules), and construct
the node itself (protocol and law tables, the actuator limits against the DBC, keys), on a
python-can ``virtual`` bus private to this process and without a run folder: nothing is
sent anywhere and no file is written.
"""

from __future__ import annotations

import contextlib
import io
import uuid
from collections.abc import Sequence
from types import ModuleType

import can

from uwarm_common.codec import DbcError, load_codec
from uwarm_common.config import ConfigError


def check_nodes(ctrl_argv: Sequence[str], plant_argv: Sequence[str],
                refused: type[Exception]) -> None:
    """Raise ``refused(one line)`` for the first input either node would refuse."""
    from controller import cli as controller_cli
    from plant_emulator import cli as plant_cli

    for role, module, argv in (("controller", controller_cli, ctrl_argv),
                               ("plant", plant_cli, plant_argv)):
        problem = node_problem(module, list(argv))
        if problem:
            raise refused(problem if role in problem else f"{role}: {problem}")


def node_problem(module: ModuleType, argv: list[str]) -> str:
    """Why the node ``module`` (its cli) would refuse ``argv``; '' when it would start.
    The exceptions are mapped as the node's own ``config_guard`` maps them."""
    args = module.build_parser().parse_args(argv)  # a bad flag: exits 2 itself, one line
    args.run_dir = None  # construct only: no log files
    try:
        cfg = module.configure(args)
        codec = load_codec(cfg.dbc or None)
        bus = can.Bus(interface="virtual", channel=f"uwarm-precheck-{uuid.uuid4().hex}")
        try:  # the node's notes (e.g. "unauthenticated") are its to print, when it starts
            with contextlib.redirect_stderr(io.StringIO()):
                module.make_node(args, cfg, codec, bus)
        finally:
            bus.shutdown()
    except (ConfigError, DbcError) as exc:
        return str(exc)
    except ValueError as exc:  # a dataclass range check after a flag override
        return f"invalid setting: {exc}"
    except Exception as exc:  # what a node would die of with a traceback: refused here
        first = (str(exc).splitlines() or [""])[0]
        return f"cannot be built with these settings: {type(exc).__name__}: {first}"
    return ""
