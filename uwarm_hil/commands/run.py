"""``uwarm-hil run``: plant, controller and a bus recorder on one bus, then a run folder.

The demo runs only on a bus named on the command line (-i/-c), on ``vcan0`` when it exists,
or on the isolated loopback bus (this command re-executes itself inside a fresh private
network namespace).  It never follows ~/.canrc or CAN_INTERFACE/CAN_CHANNEL: those may name
a real arm's bus.  The launcher is the bus's OPERATOR node and its recorder: it writes
``bus.log`` (candump; or --log-format) and shows a live status line from the status frames.

It always ends: the controller must reach ACTIVE within --startup-timeout, then the run lasts
--duration, a FAULT or ESTOP ends it early, and the stop is bounded.  SIGINT/SIGTERM stop it
in order (controller first, its zero-torque frames awaited on the bus, then the plant), the
summary is written, and the exit status is 130/143.  Exit 0 only for a complete, healthy run;
1 with ``problems`` in summary.json otherwise; 2 for bad input.
"""

from __future__ import annotations

import argparse
import os
import sys

from controller.laws import LAWS
from uwarm_common.arm_model import MODELS
from uwarm_common.bus import add_bus_arguments
from uwarm_common.cli_support import (
    CURRENT_M_S,
    DURATION,
    FEEDBACK_PERIODS,
    PROBABILITY,
    WATCHDOG_MS,
    BusConfigError,
    add_key_file_argument,
    add_nominal_error,
    add_secured_classic_argument,
    check_bus_config,
    node_frame_key,
    number,
    quiet_python_can,
    secured_dbc_path,
)
from uwarm_common.codec import DbcError, load_codec
from uwarm_common.netns import ENV_MARK, NamespaceError, isolated_command
from uwarm_hil.bus.buslog import LOG_SUFFIX
from uwarm_hil.launch.bus_policy import Refused, demo_bus, forget_can_environment
from uwarm_hil.launch.children import (
    DEMO_LIMITS,
    check_children,
    child_commands,
    resolve_law_and_model,
)
from uwarm_hil.launch.folder import prepare_run_dir, run_dir_path
from uwarm_hil.launch.live_console import isolated_with_console, without_live
from uwarm_hil.launch.pair import launch
from uwarm_hil.launch.precheck import check_nodes
from uwarm_hil.launch.supervise import LOCKSTEP_STALL_S, STARTUP_TIMEOUT_S


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_bus_arguments(p, follows_config=False)
    p.add_argument("--duration", type=DURATION, default=10.0, help="seconds of motion (10)")
    p.add_argument("--startup-timeout", type=number(0.0, 3600.0, low_open=True, unit="s"),
                   default=STARTUP_TIMEOUT_S, metavar="S",
                   help=f"give up when the controller is not ACTIVE after this long "
                        f"({STARTUP_TIMEOUT_S:g})")
    p.add_argument("--law", choices=LAWS, default=None,
                   help="control law (default: the controller config's [law] law, else "
                        "sm_pidfc_exp)")
    p.add_argument("--model", choices=MODELS, default=None,
                   help="plant arm model (default: the plant config's [plant] model, else "
                        "cylinder)")
    p.add_argument("--lockstep", action="store_true",
                   help="plant advances per torque frame: repeatable, faster than real time")
    p.add_argument("--lockstep-timeout", type=number(0.0, 3600.0, low_open=True, unit="s"),
                   default=LOCKSTEP_STALL_S, metavar="S",
                   help="with --lockstep: give up when no cycle has passed for this long once "
                        f"ACTIVE ({LOCKSTEP_STALL_S:g}; an emulated guest may need more)")
    p.add_argument("--no-phase-lock", action="store_true",
                   help="controller deadlines free-running instead of locked to feedback")
    p.add_argument("--no-realtime", action="store_true", help="no SCHED_FIFO/mlockall")
    p.add_argument("--feedback-timeout", type=FEEDBACK_PERIODS, metavar="PERIODS",
                   help="controller feedback timeout: cycles it ran without fresh feedback "
                        "(default: --controller-config's, else the demo's "
                        f"{DEMO_LIMITS['feedback_timeout_periods']}; the node's own is 3)")
    p.add_argument("--watchdog-ms", type=WATCHDOG_MS,
                   help="plant torque watchdog, counted in time the plant ran (default: "
                        f"--plant-config's, else the demo's {DEMO_LIMITS['watchdog_ms']:g}; the "
                        "node's own is 20)")
    add_nominal_error(p)
    p.add_argument("--profile", choices=("dbc", "cia402"), default="dbc",
                   help="bus profile: the project's DBC, or CANopen CiA 402 drives (the "
                        "controller as master, the plant as two drives)")
    add_secured_classic_argument(p)
    p.add_argument("--fd-key-file", "--frame-key-file", dest="fd_key_file", metavar="FILE",
                   help="with --fd or --secured-classic: the secured profile's AES-128 key for "
                        "both nodes "
                        "(16 bytes or 32 hex digits, mode 600; default $UWARM_FD_KEY_FILE); "
                        "--fd alone runs the 1 kHz frames as CAN FD frames with a freshness "
                        "value and a truncated CMAC (dbc/uwarm_fd_secoc.dbc)")
    add_key_file_argument(p, default=None)  # to both nodes and the launcher's own commands
    p.add_argument("--drop-rate", type=PROBABILITY, help="plant-side frame loss (probability)")
    p.add_argument("--current", type=CURRENT_M_S, metavar="M_PER_S", help="ocean current")
    p.add_argument("--controller-config", help="controller TOML")
    p.add_argument("--plant-config", help="plant TOML")
    p.add_argument("--out", help="run folder (default: a new runs/<time>-<law>-[<profile>-]"
                                 "<mode>-<pid>-<random>)")
    p.add_argument("--log-format", choices=sorted(LOG_SUFFIX), default="candump",
                   help="bus log format, python-can's writers (candump: bus.log)")
    p.add_argument("--log-max-bytes", type=number(65536, 2**62, integer=True), metavar="BYTES",
                   help="rotate the bus log at this size (python-can's SizedRotatingLogger)")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument("--live", action="store_true",
                   help="also start the browser console (`uwarm-hil monitor`) as a process of "
                        "its own on this bus; it prints its live: URL line")
    p.add_argument("--live-port", type=number(0, 65535, integer=True), default=0,
                   metavar="PORT", help="the console's port on 127.0.0.1 (0: a free one)")
    p.add_argument("--no-report", action="store_true",
                   help="no plots or HTML report (`uwarm-hil report RUN_DIR` makes them later)")


def main(args: argparse.Namespace) -> int:
    quiet_python_can()
    try:  # every refusal before any namespace or bus: one line, exit 2
        bus_cfg = demo_bus(args)
        forget_can_environment()
        resolved = check_bus_config(bus_cfg) if bus_cfg is not None else {}
        resolve_law_and_model(args)
        run_dir = run_dir_path(args)
        inside = {"interface": "udp_multicast", **({"fd": True} if getattr(args, "fd", False)
                                                   else {})}  # the bus after the re-run
        ctrl_argv, plant_argv = child_commands(args, bus_cfg or inside, run_dir)
        check_nodes(ctrl_argv, plant_argv, Refused)  # the nodes' own validation
        args.limits = check_children(ctrl_argv, plant_argv)
        codec = load_codec(secured_dbc_path(args) or None)
        if args.live:
            from uwarm_hil.console.launch import check_port_free

            if (busy := check_port_free(args.live_port)) is not None:
                raise Refused(f"--live: {busy}")
        prepare_run_dir(run_dir, fresh=not args.out)
        if bus_cfg is None:
            if os.environ.get(ENV_MARK):
                raise Refused("inside the isolated namespace but it is not isolated")
            argv = [sys.executable, "-m", "uwarm_hil.cli", *without_live(sys.argv[1:]), "-i",
                    "udp_multicast", "--out", str(run_dir)]  # the same folder inside (the last
            isolated = isolated_command(argv)                # --out wins); the console: here
            print("no CAN bus named and no vcan0: running on the isolated loopback bus "
                  "(private network namespace)", file=sys.stderr)
            return isolated_with_console(args, isolated, run_dir)
    except (Refused, BusConfigError, NamespaceError, DbcError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    key = node_frame_key(args)  # read and checked by check_children already
    return launch(args, resolved, bus_cfg, run_dir, codec, ctrl_argv, plant_argv, key)
