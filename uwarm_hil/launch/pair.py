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
import contextlib
import datetime as dt
import json
import os
import secrets
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from controller.laws import LAWS
from uwarm_common.arm_model import MODELS
from uwarm_common.bus import (
    ISOLATED_GROUP,
    add_bus_arguments,
    bus_flags,
    config_from_namespace,
    vcan_exists,
)
from uwarm_common.cia402_pdo import SYNC_ID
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
    add_version,
    check_bus_config,
    node_frame_key,
    number,
    open_checked_bus,
    quiet_python_can,
    secured_dbc_path,
)
from uwarm_common.codec import Codec, DbcError, load_codec
from uwarm_common.config import ConfigError, load_toml
from uwarm_common.netns import (
    ENV_MARK,
    NamespaceError,
    die_with_parent,
    is_isolated,
    isolated_command,
)
from uwarm_common.protocol import OpCommand
from uwarm_common.secoc import KEY_ENV, load_key
from uwarm_common.timing import RealtimeConfig
from uwarm_hil.bus.buslog import LOG_SUFFIX, BusRecorder, log_path, make_writer
from uwarm_hil.bus.monitor import LiveMonitor
from uwarm_hil.bus.operator import OperatorLink
from uwarm_hil.host.bare_loop import start_bare_loop, stop_bare_loop
from uwarm_hil.launch.cause import host_snapshot
from uwarm_hil.launch.precheck import check_nodes
from uwarm_hil.launch.survivor import run_inner_launcher

STARTUP_TIMEOUT_S = 60.0  # imports, DBC compile and the first exchange on a loaded VM
STOP_TIMEOUT_S = 10.0  # per node, after SIGTERM, before SIGKILL
ZERO_TORQUE_WAIT_S = 3.0
# A lockstep run is not timed (the plant steps when the controller answers; under an emulator
# a cycle took 70 ms): it has hung only when no cycle has passed for this long.
LOCKSTEP_STALL_S = 60.0
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}
NODE_DEFAULT_LIMITS = {"feedback_timeout_periods": 3, "watchdog_ms": 20.0}
# The demo's limits where neither a flag nor a node config sets one.  Measured: at the
# nodes' own limits a 10 s run at load 5 faulted FEEDBACK_STALE after 0.2 s ACTIVE on plant
# stalls of 2-3 ms (the controller's own stalls no longer count as plant silence, and the
# plant's own stalls no longer count as controller silence; what is left is one node
# running while the other does not, which a shared 2-core VM does for a few ms).
BARE_PRIORITY = RealtimeConfig().priority  # the bare reference loop runs at the nodes' default
DEMO_LIMITS = {"feedback_timeout_periods": 50, "watchdog_ms": 50.0}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the HIL pair (plant + controller) and log everything",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_version(p)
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
    p.set_defaults(func=main)


# ------------------------------------------------------------------ which bus
class Refused(ValueError):
    """Bad input for the demo: one line, exit 2."""


def demo_bus(args: argparse.Namespace) -> dict[str, Any] | None:
    """The demo's bus from the command line only; None: re-run in an isolated namespace."""
    explicit = config_from_namespace(args)
    ignored = _configured_elsewhere()
    if "interface" in explicit:
        if explicit["interface"] == "virtual":
            raise Refused("-i virtual: python-can's virtual bus connects threads of one "
                          "process, not the launcher's three processes; use vcan0 or leave "
                          "-i out for the isolated bus")
        if explicit["interface"] not in ("udp_multicast",) and not explicit.get("channel"):
            raise Refused(f"-i {explicit['interface']} without -c/--channel: the demo runs only "
                          "on a bus named on the command line")
        if explicit["interface"] == "udp_multicast":
            explicit.setdefault("channel", ISOLATED_GROUP)  # never CAN_CHANNEL's
        return explicit
    if "channel" in explicit:
        raise Refused("-c/--channel without -i/--interface: name both (e.g. -i socketcan -c "
                      "vcan0)")
    if ignored:
        print(f"note: ignoring {ignored}: the demo runs only on a bus named with -i/-c, on "
              "vcan0, or on the isolated bus", file=sys.stderr)
    if vcan_exists("vcan0"):
        return {**explicit, "interface": "socketcan", "channel": "vcan0"}
    if is_isolated():
        return {**explicit, "interface": "udp_multicast", "channel": ISOLATED_GROUP}
    return None


def forget_can_environment() -> None:
    """The children (and a re-run in the namespace) must not pick up CAN_* either."""
    for key in [k for k in os.environ if k.startswith("CAN_")]:
        del os.environ[key]


def _configured_elsewhere() -> str:
    """What ~/.canrc / CAN_* would have chosen (to say we ignore it), or ''."""
    try:
        cfg = can.util.load_config()
    except can.CanInterfaceNotImplementedError:
        return ""
    except Exception as exc:  # a malformed ~/.canrc does not matter to the demo
        return f"the python-can configuration (unreadable: {type(exc).__name__})"
    if not cfg.get("interface"):
        return ""
    where = "CAN_INTERFACE/CAN_CHANNEL" if os.environ.get("CAN_INTERFACE") else "~/.canrc"
    return f"{where} ({cfg.get('interface')} {cfg.get('channel') or ''})".replace(" )", ")")


# ------------------------------------------------------------------ the children
def child_commands(args: argparse.Namespace, bus_cfg: dict[str, Any], run_dir: Path
                   ) -> tuple[list[str], list[str]]:
    common = [*bus_flags(bus_cfg), "--run-dir", str(run_dir)]
    if args.no_realtime:
        common.append("--no-realtime")
    # limits: a flag given here, else the node's config file, else the node's default
    # a flag given here, else the node's config file, else the demo's default
    # (resolve_law_and_model): the law and model are passed unless a config names them
    ctrl = [*(["--law", args.law] if _passed(args, "law") else []), "--enable-on-start",
            *common]
    plant = [*(["--model", args.model] if _passed(args, "model") else []), *common]
    feedback_timeout, watchdog_ms = args.feedback_timeout, args.watchdog_ms
    if feedback_timeout is None and not _sets(args.controller_config,
                                              "feedback_timeout_periods"):
        feedback_timeout = DEMO_LIMITS["feedback_timeout_periods"]
    if watchdog_ms is None and not _sets(args.plant_config, "watchdog_ms"):
        watchdog_ms = DEMO_LIMITS["watchdog_ms"]
    if feedback_timeout is not None:
        ctrl += ["--feedback-timeout", str(feedback_timeout)]
    if watchdog_ms is not None:
        plant += ["--watchdog-ms", str(watchdog_ms)]
    if args.lockstep:  # the plant ends the run; in real time the launcher does
        ctrl.append("--lockstep")
        plant += ["--lockstep", "--duration", str(args.duration)]
    if args.no_phase_lock:
        ctrl.append("--no-phase-lock")
    if args.profile != "dbc":
        ctrl += ["--profile", args.profile]
        plant += ["--profile", args.profile]
    if args.profile == "cia402":  # the drives start after the controller: within our bound
        ctrl += ["--boot-timeout", str(args.startup_timeout)]
    if args.key_file:  # a path: the key itself is never on a command line (ps shows those)
        key_file = str(Path(args.key_file).resolve())
        ctrl += ["--key-file", key_file]
        plant += ["--key-file", key_file]
    if args.fd_key_file:
        ctrl += ["--fd-key-file", args.fd_key_file]
        plant += ["--fd-key-file", args.fd_key_file]
    if getattr(args, "secured_classic", False):
        ctrl.append("--secured-classic")
        plant.append("--secured-classic")
    if args.nominal_error is not None:
        ctrl += ["--nominal-error", str(args.nominal_error)]
    if args.drop_rate is not None:
        plant += ["--drop-rate", str(args.drop_rate)]
    if args.current is not None:
        plant += ["--current", str(args.current)]
    if args.controller_config:
        ctrl += ["--config", args.controller_config]
    if args.plant_config:
        plant += ["--config", args.plant_config]
    return ctrl, plant


def resolve_law_and_model(args: argparse.Namespace) -> None:
    """``args.law`` / ``args.model`` as the nodes will run them: the flag, else the node's
    config (``[law] law``, ``[plant] model``), else the demo's default.  A config's law was
    silently overridden by the flag's default before."""
    args.law_from = "flag" if args.law else None
    args.model_from = "flag" if args.model else None
    if not args.law:
        law = _value(args.controller_config, "law", "law")
        args.law, args.law_from = (law, "controller config") if isinstance(law, str) \
            else ("sm_pidfc_exp", "default")
    if not args.model:
        model = _value(args.plant_config, "plant", "model")
        args.model, args.model_from = (model, "plant config") if isinstance(model, str) \
            else ("cylinder", "default")


def _passed(args: argparse.Namespace, name: str) -> bool:
    return bool(getattr(args, name)) and getattr(args, f"{name}_from", "flag") != \
        f"{'controller' if name == 'law' else 'plant'} config"


def _value(config: str | None, section: str, key: str) -> object:
    """``[section] key`` of a node's TOML, or None (a bad file is refused by check_children)."""
    if not config:
        return None
    try:
        table = load_toml(config).get(section)
    except ConfigError:
        return None
    return table.get(key) if isinstance(table, dict) else None


def _sets(config: str | None, key: str) -> bool:
    """Whether a node's TOML sets ``key`` (then it, not the demo, decides)."""
    if not config:
        return False
    try:
        return key in load_toml(config)
    except ConfigError:
        return False  # refused with its reason by check_children


def limits_line(limits: dict[str, Any]) -> str:
    """The limits a run uses, and how they stand against the nodes' defaults."""
    ft, wd = limits["feedback_timeout_periods"], limits["watchdog_ms"]
    d_ft, d_wd = NODE_DEFAULT_LIMITS.values()
    notes = [f"{what} {'looser' if v > d else 'stricter'} than the node default {d:g}"
             for what, v, d in (("feedback timeout", ft, d_ft), ("watchdog", wd, d_wd))
             if v is not None and v != d]
    return (f"safety limits: controller feedback timeout {ft} periods, plant watchdog "
            f"{wd:g} ms" + (f"  ({'; '.join(notes)})" if notes else "  (the nodes' defaults)"))


def check_children(ctrl: list[str], plant: list[str]) -> dict[str, Any]:
    """Parse and configure both nodes here exactly as they will: a mistake is refused
    before any bus is opened, not found in a child's log.  Returns the safety limits they
    will use."""
    from controller import cli as controller_cli
    from plant_emulator import cli as plant_cli

    cfgs = []
    for module, argv in ((controller_cli, ctrl), (plant_cli, plant)):
        ns = module.build_parser().parse_args(argv)  # exits 2 itself on a bad flag
        try:
            cfg = module.configure(ns)
            if cfg.dbc:
                load_codec(cfg.dbc)
        except (ConfigError, DbcError) as exc:
            raise Refused(str(exc)) from None
        except ValueError as exc:
            raise Refused(f"invalid setting: {exc}") from None
        cfgs.append(cfg)
    env_key = os.environ.get(KEY_ENV, "")
    return {"feedback_timeout_periods": getattr(cfgs[0], "feedback_timeout_periods", None),
            "watchdog_ms": getattr(cfgs[1], "watchdog_ms", None),
            # the operator key each node checks commands with: --key-file, else its
            # config's key_file, else $UWARM_KEY_FILE (as the nodes choose)
            "operator_key": {role: (str(Path(k).resolve()) if k else None) for role, k in (
                ("controller", getattr(cfgs[0], "key_file", "") or env_key),
                ("plant", getattr(cfgs[1], "key_file", "") or env_key))}}


def keys_line(keys: dict[str, str | None]) -> str:
    """Which operator key the nodes check ENABLE/RESET with (none: anyone on the bus can)."""
    if len(set(keys.values())) == 1:
        key = next(iter(keys.values()))
        return (f"operator commands: authenticated (key {key}, both nodes)" if key else
                "operator commands: unauthenticated (no --key-file, key_file or "
                f"${KEY_ENV}): anyone on the bus can ENABLE and RESET")
    return "operator commands: " + ", ".join(
        f"{role} {'key ' + k if k else 'unauthenticated'}" for role, k in keys.items())


def run_dir_path(args: argparse.Namespace) -> Path:
    """--out, or a new folder under runs/.  The default name carries this process's id and a
    random suffix after the time: two runs started in the same millisecond differ (the id),
    and so does a later run that happens to get a recycled id (the suffix)."""
    if args.out:
        return Path(args.out).resolve()
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    unique = f"{os.getpid()}-{secrets.token_hex(2)}"
    return Path(f"runs/{stamp}-{run_kind(args)}-{unique}").resolve()


def run_kind(args: argparse.Namespace) -> str:
    """The law, the profile where it is not the DBC's (cia402, fd, secured-classic) and the
    mode: what a folder name in runs/ says about its run."""
    profile = getattr(args, "profile", "dbc")
    if profile == "dbc":
        profile = "fd" if getattr(args, "fd", False) else \
            "secured-classic" if getattr(args, "secured_classic", False) else ""
    mode = "lockstep" if args.lockstep else "realtime"
    return "-".join(p for p in (args.law, profile, mode) if p)


def prepare_run_dir(run_dir: Path, *, fresh: bool) -> None:
    """Create the run folder; ``fresh`` (the default name): it must not exist yet, so no
    run ever writes into another's folder (mkdir is the exclusive claim)."""
    try:
        if fresh:
            run_dir.parent.mkdir(parents=True, exist_ok=True)
            try:
                run_dir.mkdir()  # the exclusive claim
            except FileExistsError:
                raise Refused(f"run folder {run_dir}: already exists (another run made it); "
                              "start again, or name one with --out") from None
        else:
            run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise Refused(f"run folder {run_dir}: not writable ({exc.strerror or exc}); expected a "
                      "writable directory (--out)") from None


def start(module: str, argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    """A node that dies with the launcher (PDEATHSIG) and ignores the terminal's Ctrl-C
    (own process group): the launcher stops it, in order."""
    with log.open("w") as out:
        return subprocess.Popen([sys.executable, "-m", module, *argv], stdout=out,
                                stderr=subprocess.STDOUT, preexec_fn=die_with_parent)


def stop_process(proc: subprocess.Popen[bytes], problems: list[str], name: str) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        problems.append(f"{name} did not stop within {STOP_TIMEOUT_S:g} s of SIGTERM: killed")
        proc.kill()
        proc.wait()


def wait_until(predicate: Any, timeout: float, *, step: float = 0.01) -> bool:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() >= end:
            return False
        time.sleep(step)
    return True


# ------------------------------------------------------------------ the run
@dataclass
class Outcome:
    problems: list[str] = field(default_factory=list)
    signal_name: str | None = None
    active_s: float = 0.0
    reached_active: bool = False
    duration_done: bool = False


def write_report(run_dir: Path, skip: str) -> None:
    """The plots and HTML page, unless ``skip`` says why not."""
    if skip:
        print(f"report: skipped ({skip}; `uwarm-hil report {run_dir}` makes it)")
        return
    try:
        from uwarm_hil.reporting.report import render

        print(f"report: {render(run_dir)}")
    except ImportError as exc:  # the plots extra is not installed
        print(f"report: skipped ({exc.name} not installed: pip install 'uwarm-hil[plots]')")
    except OSError as exc:
        print(f"report: not written ({exc.strerror or exc})")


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


def without_live(argv: list[str]) -> list[str]:
    """The inner launcher's arguments: the console runs outside, where the browser is."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--live-port":
            skip = True
        elif a != "--live" and not a.startswith("--live-port="):
            out.append(a)
    return out


def isolated_with_console(args: argparse.Namespace, isolated: list[str], run_dir: Path) -> int:
    """The inner launcher, and with --live the console: serving here, reading the bus in the
    namespace (it joins it by unshare's PID; needs root)."""
    if not args.live:
        return run_inner_launcher(isolated, run_dir)  # its summary, or ours if none
    from uwarm_hil.console.launch import ConsoleNotStarted, start_console, stop_console

    consoles = []

    def on_start(pid: int) -> None:
        try:
            proc, line = start_console(["-i", "udp_multicast"], args.live_port,
                                       run_dir / "console.json", bus_netns_of=pid)
        except ConsoleNotStarted as exc:
            print(f"error: --live: the console did not start: {exc}; the run goes on without "
                  "it", file=sys.stderr)
            return
        consoles.append(proc)
        print(line, file=sys.stderr, flush=True)

    try:
        return run_inner_launcher(isolated, run_dir, on_start)
    finally:
        for proc in consoles:
            stop_console(proc)
            _console_summary_line(run_dir)


def _console_summary_line(run_dir: Path) -> None:
    from uwarm_hil.console.launch import console_line

    line = console_line(run_dir / "console.json")
    if line:
        print(line, file=sys.stderr)


def operator_key(args: argparse.Namespace) -> bytes | None:
    """The controller's operator key, for the launcher's own commands (checked already)."""
    path = getattr(args, "limits", {}).get("operator_key", {}).get("controller")
    return load_key(path) if path else None


def frames_label(args: argparse.Namespace, key: bytes | None) -> str:
    if key is None:
        return ""
    return "  frames: secured " + ("classic" if getattr(args, "secured_classic", False)
                                  else "CAN FD")


def launch(args: argparse.Namespace, resolved: dict[str, Any], bus_cfg: dict[str, Any],
           run_dir: Path, codec: Codec, ctrl_argv: list[str], plant_argv: list[str],
           key: bytes | None = None) -> int:
    mode = "lockstep" if args.lockstep else "realtime"
    print(f"run folder: {run_dir}\nbus: {resolved.get('interface')} {resolved.get('channel')}  "
          f"mode: {mode}  law: {args.law}  plant: {args.model}"
          f"{frames_label(args, key)}\n{limits_line(args.limits)}\n"
          f"{keys_line(args.limits['operator_key'])}", file=sys.stderr)
    try:
        bus = open_checked_bus(bus_cfg)
    except (BusConfigError, NamespaceError) as exc:
        print(f"error: cannot open the CAN bus: {exc}", file=sys.stderr)
        return 2
    console = None
    if args.live:  # a process of its own, never a thread of this launcher
        from uwarm_hil.console.launch import ConsoleNotStarted, start_console

        try:
            console, line = start_console(bus_flags(bus_cfg), args.live_port,
                                          run_dir / "console.json")
        except ConsoleNotStarted as exc:
            bus.shutdown()
            print(f"error: --live: the console did not start: {exc}", file=sys.stderr)
            return 2
        print(line, file=sys.stderr, flush=True)
    monitor = LiveMonitor(codec, key, args.profile)
    recorder = BusRecorder(bus, codec, make_writer(log_path(run_dir, args.log_format),
                                                   args.log_max_bytes), [monitor])
    outcome = Outcome()
    received: list[int] = []

    def on_signal(signum: int, _frame: object) -> None:
        received.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    args.host_before = host_snapshot()  # what the host is, and its steal counters
    bare = None  # the host's floor for a wake-up, measured beside the run
    bare_out = run_dir / "bare_loop.json"
    if not args.lockstep and not args.no_realtime:
        bare = start_bare_loop(args.duration + args.startup_timeout + 60.0, BARE_PRIORITY,
                               bare_out)
    recorder.start()
    t0 = time.monotonic()
    ctrl = plant = None
    try:
        ctrl = start("controller.cli", ctrl_argv, run_dir / "controller.log")
        plant = supervise(args, monitor, ctrl, run_dir, plant_argv, received, outcome, t0)
    finally:
        if received:
            outcome.signal_name = signal.Signals(received[0]).name
        stop_nodes(args, bus, codec, monitor, ctrl, plant, outcome)
        args.bare_loop = stop_bare_loop(bare, bare_out) if bare is not None else None
        recorder.stop()
        bus.shutdown()
        if console is not None:
            from uwarm_hil.console.launch import stop_console

            stop_console(console)
        for s, h in old.items():
            signal.signal(s, h)
    if not args.quiet:
        sys.stderr.write(monitor.line(time.monotonic() - t0).lstrip("\r") + "\n")
    from uwarm_hil.launch.summary import print_summary, summarize

    try:
        summary = summarize(run_dir, args, resolved, monitor, recorder.report(), outcome,
                            ctrl.returncode if ctrl else None,
                            plant.returncode if plant else None)
    except OSError as exc:  # a full or failing disk: say so, no traceback
        print(f"error: cannot write the run folder's summary: {exc.strerror or exc} "
              f"({getattr(exc, 'filename', None) or run_dir})", file=sys.stderr)
        return EXIT_SIGNAL.get(signal.Signals(received[0]), 1) if received else 1
    print_summary(summary)
    if console is not None:
        _console_summary_line(run_dir)
    # stopped by a signal: the user wants the prompt back, not plots (35 s under load)
    write_report(run_dir, "--no-report" if args.no_report else
                 f"stopped by {signal.Signals(received[0]).name}" if received else "")
    if received:
        return EXIT_SIGNAL.get(signal.Signals(received[0]), 1)
    if summary["ok"]:
        return 0
    return 3 if summary.get("host_could_not_keep_real_time") else 1


def supervise(args: argparse.Namespace, monitor: LiveMonitor, ctrl: subprocess.Popen[bytes],
              run_dir: Path, plant_argv: list[str], received: list[int], outcome: Outcome,
              t0: float) -> subprocess.Popen[bytes] | None:
    """Start the plant once the controller is on the bus, then watch until the run ends."""
    startup_end = t0 + args.startup_timeout
    status_id = monitor.codec["CONTROLLER_STATUS"].frame_id
    wait_until(lambda: monitor.counts.get(status_id, 0) > 0 or ctrl.poll() is not None
               or bool(received), args.startup_timeout)
    if received:
        return None
    if ctrl.poll() is not None:
        outcome.problems.append(f"controller exited during start-up (exit {ctrl.returncode}; "
                                "see controller.log)")
        return None
    if monitor.counts.get(status_id, 0) == 0:
        outcome.problems.append(f"no controller status on the bus within "
                                f"{args.startup_timeout:g} s (--startup-timeout)")
        return None
    plant = start("plant_emulator.cli", plant_argv, run_dir / "plant.log")
    tty = sys.stderr.isatty()
    next_line = 0.0
    active_since: float | None = None
    run_end = float("inf")
    # the frame the controller sends once a cycle: SYNC in the CiA 402 profile
    cycle_id = SYNC_ID if args.profile == "cia402" else monitor.codec["TORQUE_COMMAND"].frame_id
    cycles, last_cycle = 0, time.monotonic()
    while not received:
        now = time.monotonic()
        if monitor.counts.get(cycle_id, 0) != cycles:
            cycles, last_cycle = monitor.counts.get(cycle_id, 0), now
        for proc, name in ((ctrl, "controller"), (plant, "plant")):
            if proc.poll() is not None and not (args.lockstep and name == "plant"):
                outcome.problems.append(f"{name} exited during the run (exit "
                                        f"{proc.returncode}; see {name}.log)")
        if outcome.problems:
            break
        if args.lockstep and active_since is not None and \
                plant_finished(run_dir, time.time() - (now - t0)):
            # the plant has stepped its duration and is exiting: a controller that faults
            # now (no feedback for 1 s on a loaded machine) faults after the run; the plant
            # is let exit on its own (a SIGTERM in its teardown would be its exit code)
            with contextlib.suppress(subprocess.TimeoutExpired):
                plant.wait(timeout=60)
            outcome.duration_done = plant.returncode == 0
            if plant.returncode not in (0, None):
                outcome.problems.append(f"plant exited with {plant.returncode} (see plant.log)")
            break
        state = monitor.state
        if state in ("FAULT", "ESTOP"):
            outcome.problems.append(f"controller went {state} during the run")
            break
        if active_since is None:
            if state == "ACTIVE":
                active_since = last_cycle = now
                outcome.reached_active = True
                if not args.lockstep:
                    run_end = now + args.duration
            elif now > startup_end:
                outcome.problems.append(f"controller not ACTIVE within {args.startup_timeout:g}"
                                        f" s (--startup-timeout); last state {state}")
                break
        elif state != "ACTIVE" and not args.lockstep:
            outcome.problems.append(f"controller left ACTIVE ({state}) before the end")
            break
        if args.lockstep and plant.poll() is not None:
            outcome.duration_done = plant.returncode == 0
            if plant.returncode != 0:
                outcome.problems.append(f"plant exited with {plant.returncode} (see plant.log)")
            break
        if args.lockstep and active_since is not None and \
                now - last_cycle >= args.lockstep_timeout:
            outcome.problems.append(f"lockstep run hung: no cycle for {args.lockstep_timeout:g}"
                                    f" s (--lockstep-timeout; {cycles} frames 0x{cycle_id:03X} "
                                    "so far)")
            break
        if now >= run_end:
            outcome.duration_done = True
            break
        if not args.quiet and now >= next_line:
            line = monitor.line(now - t0)  # a live line on a terminal; every 2 s into a file
            sys.stderr.write(line if tty else line.lstrip("\r") + "\n")
            sys.stderr.flush()
            next_line = now + (0.25 if tty else 2.0)
        time.sleep(0.01)
    if active_since is not None:
        outcome.active_s = time.monotonic() - active_since
    return plant


def plant_finished(run_dir: Path, since: float) -> bool:
    """The plant wrote its summary (after ``since``, wall clock: not a previous run's in the
    same folder) with its duration reached: in lockstep the run is done."""
    path = run_dir / "plant_summary.json"
    try:
        if path.stat().st_mtime < since:
            return False
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return bool(data.get("stop_reason") == "duration reached")


def stop_nodes(args: argparse.Namespace, bus: can.BusABC, codec: Codec, monitor: LiveMonitor,
               ctrl: subprocess.Popen[bytes] | None, plant: subprocess.Popen[bytes] | None,
               outcome: Outcome) -> None:
    """Controller first (its last frames are zero torque, awaited on the bus), then plant."""
    zero_before = monitor.zero_torque_frames
    if ctrl is not None:
        if ctrl.poll() is None and not args.lockstep:
            try:  # end of motion: drives off, then stop (with the controller's key, if any)
                OperatorLink(bus, codec, operator_key(args)).send(OpCommand.DISABLE)
            except can.CanError as exc:
                outcome.problems.append(f"could not send DISABLE: {exc}")
        was_running = ctrl.poll() is None
        stop_process(ctrl, outcome.problems, "controller")
        # (the DBC profile's TORQUE_COMMAND; CiA 402 drives get their controlword instead)
        if was_running and outcome.reached_active and args.profile == "dbc" and not wait_until(
                lambda: monitor.zero_torque_frames > zero_before, ZERO_TORQUE_WAIT_S):
            outcome.problems.append("the controller's final zero-torque frames were not seen "
                                    "on the bus")
    if plant is not None:
        stop_process(plant, outcome.problems, "plant")
