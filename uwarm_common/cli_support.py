"""What every console script shares: bus flags, checked argument types, one-line errors
(exit 2, before any bus is opened), signal handling."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import math
import signal
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NoReturn, Protocol, TypeVar

import can

from uwarm_common.bus import add_bus_arguments, config_from_namespace, open_bus
from uwarm_common.cli_base import (  # re-exported: every console script's base
    EXIT_CONFIG,
    OneLineParser,
    add_version,
    quiet_python_can,
)
from uwarm_common.codec import Codec, DbcError, load_codec
from uwarm_common.config import ConfigError
from uwarm_common.netns import NamespaceError

if TYPE_CHECKING:
    from pathlib import Path  # at run time imported where used (start-up time)

# Safety caps: beyond these a lost controller leaves the drives on for too long.
MAX_WATCHDOG_MS = 1000.0
MAX_FEEDBACK_TIMEOUT_PERIODS = 1000
MAX_RATE_HZ = 10000.0
MAX_DURATION_S = 30 * 24 * 3600.0

# python-can interfaces whose Python dependency is an optional extra of python-can
PIP_EXTRA = {"serial": "serial", "seeedstudio": "seeedstudio", "neovi": "neovi",
             "canalystii": "canalystii", "cantact": "cantact", "gs_usb": "gs-usb",
             "nixnet": "nixnet", "udp_multicast": "multicast", "pcan": "pcan",
             "sontheim": "sontheim", "canine": "canine", "zlgcan": "zlgcan",
             "candle": "candle", "cvector": "cvector", "remote": "remote"}
# interfaces that cannot open without these keys (python-can raises a TypeError)
REQUIRED_KEYS = {"kvaser": ("channel",), "vector": ("channel",), "pcan": (),
                 "socketcand": ("channel", "host", "port"), "serial": ("channel",),
                 "slcan": ("channel",), "seeedstudio": ("channel",), "robotell": ("channel",)}


def parser_with_bus(prog: str, description: str) -> argparse.ArgumentParser:
    parser = OneLineParser(prog=prog, description=description)
    add_version(parser)
    add_bus_arguments(parser)
    return parser


# ------------------------------------------------------------------ argument types
def number(low: float | None = None, high: float | None = None, *, low_open: bool = False,
           unit: str = "", integer: bool = False) -> Callable[[str], Any]:
    """An argparse ``type=``: a finite number in a range, refused with what was expected."""
    lo = "(" if low_open else "["
    span = f"{lo}{'-inf' if low is None else f'{low:g}'}, {'inf' if high is None else f'{high:g}'}]"
    what = f"{'an integer' if integer else 'a finite number'} in {span}{' ' + unit if unit else ''}"

    def parse(text: str) -> Any:
        try:
            value: Any = int(text, 10) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {what}") from None
        bad = (not math.isfinite(value) or (low is not None and (value < low or
               (low_open and value == low))) or (high is not None and value > high))
        if bad:
            raise argparse.ArgumentTypeError(f"{text}: expected {what}")
        return value

    parse.__name__ = "integer" if integer else "number"  # argparse names the type in errors
    return parse


DURATION = number(0.0, MAX_DURATION_S, low_open=True, unit="s")
NODE_DURATION = number(0.0, MAX_DURATION_S, unit="s")  # a node's 0: until stopped
# simulated seconds (paper, pareto, compare): a run needs a few steps of motion for its
# metrics, and beyond an hour its traces no longer fit in memory (the campaign's bounds)
SIM_DURATION = number(0.01, 3600.0, unit="s")
RATE_HZ = number(10.0, MAX_RATE_HZ, unit="Hz")
FRACTION = number(-0.9, 0.9)
PROBABILITY = number(0.0, 1.0, low_open=False)
WATCHDOG_MS = number(0.0, MAX_WATCHDOG_MS, low_open=True, unit="ms")
FEEDBACK_PERIODS = number(1, MAX_FEEDBACK_TIMEOUT_PERIODS, integer=True, unit="periods")
SUBSTEPS = number(1, 100, integer=True)
CURRENT_M_S = number(0.0, 10.0, unit="m/s")
NOISE_COUNTS = number(0.0, 1e6, unit="counts")
COUNT = number(1, 10**9, integer=True)


class _OldName(argparse.Action):
    """An option's deprecated spelling: it still works, and says its new name once."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        if option_string in OLD_NAMES:
            print(f"note: {option_string} is now {OLD_NAMES[option_string]} (the old name "
                  "still works, deprecated)", file=sys.stderr)
        setattr(namespace, self.dest, values)


OLD_NAMES = {"--model-error": "--nominal-error"}


def add_nominal_error(parser: argparse.ArgumentParser, default_note: str = "") -> None:
    """``--nominal-error FRACTION`` (old name ``--model-error``): what the controller
    believes about the arm, never the plant (a campaign's plant spread is the arm's own
    parameters).  Same convention for both: factors on Table 1 (controller.config)."""
    parser.add_argument(
        "--nominal-error", "--model-error", dest="nominal_error", type=FRACTION,
        metavar="FRACTION", action=_OldName,
        help="the controller's nominal model off by +-FRACTION (e.g. 0.3: masses and drag "
             "+30 %%, added mass and friction -30 %%; the plant is unchanged)"
             + (f"; {default_note}" if default_note else "")
             + ". --model-error: its old name")


def add_role_arguments(parser: argparse.ArgumentParser, duration_help: str) -> None:
    """The flags both roles take, beyond python-can's bus flags."""
    parser.add_argument("--config", help="TOML configuration (see the *.example.toml files)")
    parser.add_argument("--dbc", help="DBC file (default: the packaged dbc/uwarm.dbc)")
    parser.add_argument("--duration", type=NODE_DURATION, help=duration_help + " (0: until "
                        "stopped)")
    parser.add_argument("--lockstep", action="store_true",
                        help="one period per exchange of frames (repeatable, faster than real "
                             "time)")
    parser.add_argument("--no-realtime", action="store_true",
                        help="do not ask for SCHED_FIFO, mlockall, gc freeze")
    parser.add_argument("--out", dest="run_dir", metavar="RUN_DIR",
                        help="write the logs and the summary here on exit (the run folder, "
                             "as --out of every uwarm-hil command)")
    parser.add_argument("--run-dir", dest="run_dir", help=argparse.SUPPRESS)  # the old name
    parser.add_argument("--fd-key-file", "--frame-key-file", dest="fd_key_file",
                        metavar="FILE",
                        help="with --fd or --secured-classic (DBC profile): the secured "
                             "profile's AES-128 key (16 bytes or 32 hex digits, mode 600; "
                             "default $UWARM_FD_KEY_FILE): the 1 kHz frames carry a freshness "
                             "value and a truncated CMAC")
    add_secured_classic_argument(parser)
    add_key_file_argument(parser, default=None)


def add_key_file_argument(parser: argparse.ArgumentParser, default: str | None) -> None:
    """The operator-command key, the same flag on every node and tool (the config key is
    ``key_file``, the environment variable $UWARM_KEY_FILE; `uwarm-hil keygen` makes one)."""
    parser.add_argument("--key-file", metavar="FILE", default=default,
                        help="operator-command key (AES-128: 16 bytes or 32 hex digits, mode "
                             "600; `uwarm-hil keygen FILE` writes one); overrides the config's "
                             "key_file; default $UWARM_KEY_FILE")


def add_secured_classic_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--secured-classic", action="store_true",
                        help="the secured classic CAN profile (dbc/uwarm_classic_secoc.dbc, "
                             "needs --frame-key-file): TORQUE_COMMAND carries a 4-bit "
                             "truncated freshness and a 24-bit CMAC in its 8 bytes")


def role_overrides(args: argparse.Namespace) -> dict[str, object]:
    """Config changes from the shared flags (``dataclasses.replace`` keywords)."""
    from uwarm_common.timing import RealtimeConfig

    changes: dict[str, object] = {}
    if args.duration is not None:
        changes["duration_s"] = args.duration
    if args.lockstep:
        changes["lockstep"] = True
    if args.no_realtime:
        changes["realtime"] = RealtimeConfig(enabled=False)
    if args.dbc:
        changes["dbc"] = args.dbc
    if getattr(args, "key_file", None):
        changes["key_file"] = args.key_file
    return changes


def node_parser(prog: str, description: str, duration_help: str) -> argparse.ArgumentParser:
    """A node's parser (uwarm-controller, uwarm-plant): --version, python-can's bus flags and
    the flags both roles take."""
    parser = parser_with_bus(prog, description)
    add_role_arguments(parser, duration_help)
    return parser


def add_profile_argument(parser: argparse.ArgumentParser, cia402: str) -> None:
    """``--profile dbc|cia402``, both roles' (``cia402``: what that profile is, for this role)."""
    parser.add_argument("--profile", choices=("dbc", "cia402"), default="dbc",
                        help=f"bus profile: the project's DBC (default) or {cia402}")


def with_role_flags(cfg: C, args: argparse.Namespace, changes: dict[str, object]) -> C:
    """A node's config with the shared flags (``role_overrides``), the role's own ``changes``
    and the DBC its profile flags select (``profile_dbc``, checked before any bus opens)."""
    cfg = dataclasses.replace(cfg, **(role_overrides(args) | changes))  # type: ignore[type-var]
    return dataclasses.replace(cfg, dbc=profile_dbc(args, cfg.dbc))  # type: ignore[type-var]


def secured_profile(args: argparse.Namespace) -> bool:
    """``--fd`` on the DBC profile: the secured CAN FD profile (dbc/uwarm_fd_secoc.dbc, a key);
    python-can's own --fd also opens the bus for CAN FD frames."""
    return bool(getattr(args, "fd", False)) and getattr(args, "profile", "dbc") == "dbc"


def secured_classic(args: argparse.Namespace) -> bool:
    """``--secured-classic`` on the DBC profile (dbc/uwarm_classic_secoc.dbc, a key)."""
    return bool(getattr(args, "secured_classic", False)) \
        and getattr(args, "profile", "dbc") == "dbc"


def secured_dbc_path(args: argparse.Namespace) -> str:
    """The DBC a secured profile flag selects ("" for the classic unsecured profile)."""
    from uwarm_common.secured import CLASSIC_DBC_PATH, FD_DBC_PATH

    if secured_profile(args):
        return str(FD_DBC_PATH)
    return str(CLASSIC_DBC_PATH) if secured_classic(args) else ""


def profile_dbc(args: argparse.Namespace, dbc: str) -> str:
    """The DBC a DBC-profile node uses, checked against --fd / --secured-classic (and the key
    read) before any bus is opened: each flag defaults to its secured DBC and needs the key; a
    secured DBC needs its flag."""
    from uwarm_common.secured import check_profile_choice, frame_key

    fd, classic = secured_profile(args), secured_classic(args)
    if getattr(args, "fd_key_file", None) and not (fd or classic):
        raise ConfigError("--fd-key-file is the secured CAN FD profile's key: add --fd (DBC "
                          "profile only; or --secured-classic)")
    if getattr(args, "profile", "dbc") != "dbc":
        if getattr(args, "secured_classic", False):
            raise ConfigError("--secured-classic is a DBC-profile option (not --profile "
                              f"{args.profile})")
        return dbc
    if fd and classic:
        raise ConfigError("--fd and --secured-classic are two profiles: give one")
    path = dbc or secured_dbc_path(args)
    if fd or classic:
        frame_key(args.fd_key_file, "--fd" if fd else "--secured-classic")
    if path:
        check_profile_choice(load_codec(path), fd, classic)
    return path


def node_frame_key(args: argparse.Namespace) -> bytes | None:
    """The secured profile's key for a node (None: the classic profile)."""
    from uwarm_common.secured import frame_key

    if not (secured_profile(args) or secured_classic(args)):
        return None
    return frame_key(args.fd_key_file, "--fd" if secured_profile(args) else "--secured-classic")


def check_limit(name: str, value: float, low: float, high: float, unit: str,
                low_open: bool = True) -> None:
    """A safety limit from any source (flag or TOML): finite and within the cap."""
    below = value <= low if low_open else value < low
    if not math.isfinite(value) or below or value > high:
        raise ConfigError(f"{name} = {value:g}: expected {'>' if low_open else '>='} {low:g} "
                          f"and <= {high:g} {unit} (a larger value leaves the drives on after "
                          "a lost node)")


# ------------------------------------------------------------------ the bus
def check_bus_config(config: dict[str, Any]) -> dict[str, Any]:
    """Everything about a bus config that can be refused without opening it.  Returns the
    resolved config; raises ``BusConfigError`` with one line naming the problem."""
    from uwarm_common.bus import resolve_config, socketcan_available

    try:
        resolved = resolve_config(config)
    except NamespaceError:
        raise
    except can.CanInterfaceNotImplementedError as exc:
        if "Unknown interface type" in str(exc):
            name = str(exc).split('"')[1] if '"' in str(exc) else "?"
            if name == "None":  # python-can's word for "none named anywhere"
                raise BusConfigError(NO_INTERFACE) from None
            raise BusConfigError(f"interface {name!r} is not a python-can interface; expected "
                                 f"one of {', '.join(sorted(can.interfaces.VALID_INTERFACES))}"
                                 ) from None
        raise BusConfigError(str(exc)) from None
    except Exception as exc:  # configparser errors: a malformed ~/.canrc
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BusConfigError(f"cannot read the python-can configuration (~/.canrc, "
                             f"CAN_* variables): {type(exc).__name__}: {first}") from None
    if not resolved.get("interface"):
        raise BusConfigError(NO_INTERFACE)
    interface = str(resolved.get("interface", ""))
    if interface not in can.interfaces.VALID_INTERFACES:
        raise BusConfigError(f"interface {interface!r} is not a python-can interface; expected "
                             f"one of {', '.join(sorted(can.interfaces.VALID_INTERFACES))}")
    missing = [k for k in REQUIRED_KEYS.get(interface, ()) if resolved.get(k) in (None, "")]
    if missing:
        flags = {"channel": "-c/--channel"}
        need = ", ".join(flags.get(k, f"--bus-kwargs {k}=...") for k in missing)
        raise BusConfigError(f"interface {interface!r} needs {need}")
    if interface == "socketcan" and not socketcan_available():
        raise BusConfigError("interface 'socketcan': this kernel has no SocketCAN (AF_CAN: "
                             "errno 97); load the can/vcan modules or use another interface "
                             "(e.g. `uwarm-hil isolated -- ...` with -i udp_multicast)")
    module = can.interfaces.BACKENDS.get(interface, ("", ""))[0]
    if module:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise BusConfigError(f"interface {interface!r}: cannot import {exc.name or module}"
                                 f"{_extra_hint(interface)}") from None
    return resolved


def _extra_hint(interface: str) -> str:
    extra = PIP_EXTRA.get(interface)
    return f"; install it with: pip install 'python-can[{extra}]'" if extra else ""


NO_INTERFACE = ("no CAN interface named: pass -i/--interface and -c/--channel (e.g. -i socketcan "
                "-c can0), or set CAN_INTERFACE/CAN_CHANNEL or ~/.canrc")


class BusConfigError(ValueError):
    """A bus cannot be opened as configured; the message is one line."""


def open_checked_bus(config: dict[str, Any]) -> can.BusABC:
    """Open a bus, with python-can's many failure types mapped to one ``BusConfigError``."""
    check_bus_config(config)
    try:
        return open_bus(config)
    except NamespaceError:
        raise
    except (can.CanInterfaceNotImplementedError, ImportError) as exc:
        interface = str(config.get("interface", ""))
        raise BusConfigError(f"interface {interface!r}: {exc}{_extra_hint(interface)}") \
            from None
    except (can.CanError, OSError, ValueError, TypeError) as exc:
        raise BusConfigError(f"{type(exc).__name__}: {exc}") from None


def open_bus_or_exit(namespace: argparse.Namespace) -> can.BusABC:
    try:
        return open_checked_bus(config_from_namespace(namespace))
    except (NamespaceError, BusConfigError) as exc:
        fail(f"cannot open the CAN bus: {exc}")


def check_bus_or_exit(namespace: argparse.Namespace) -> dict[str, Any]:
    try:
        return check_bus_config(config_from_namespace(namespace))
    except (NamespaceError, BusConfigError) as exc:
        fail(f"cannot open the CAN bus: {exc}")


def fail(message: str, code: int = EXIT_CONFIG) -> NoReturn:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(code)


def config_guard(build: Callable[[], Any]) -> Any:
    """Run a configure step; a config or DBC mistake exits 2 before any frame is sent."""
    try:
        return build()
    except (ConfigError, DbcError) as exc:
        fail(str(exc))
    except ValueError as exc:  # a dataclass range check after a flag override
        fail(f"invalid setting: {exc}")


def on_stop_signals(handler: Callable[..., None]) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)


class Node(Protocol):
    bus: can.BusABC

    def run(self) -> None: ...
    def stop(self, *_: object) -> None: ...
    def save(self, run_dir: str) -> None: ...


class HasDbc(Protocol):
    @property
    def dbc(self) -> str: ...


C = TypeVar("C", bound=HasDbc)
N = TypeVar("N", bound=Node)


def probe_writable(d: Path) -> None:
    """OSError unless a file can be made in the folder ``d`` now."""
    probe = d / ".write-test"
    probe.write_bytes(b"")
    probe.unlink()


def check_run_dir(path: str | None) -> None:
    """The run folder must be creatable and writable before anything starts."""
    if not path:
        return
    from pathlib import Path

    d = Path(path)
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe_writable(d)
    except OSError as exc:
        fail(f"run folder {d}: not writable ({exc.strerror or exc}); expected a writable "
             "directory")


def check_operator_key(configured: str) -> None:
    """The operator key a node will load (--key-file, key_file, $UWARM_KEY_FILE), read
    before any bus is opened: a missing or readable-by-others key is exit 2 first."""
    import os

    from uwarm_common.secoc import KEY_ENV, load_key

    path = configured or os.environ.get(KEY_ENV, "")
    if path:
        config_guard(lambda: load_key(path))


def serve(args: argparse.Namespace, configure: Callable[[], C],
          make_node: Callable[[C, Codec, can.BusABC], N]) -> N:
    """A role's whole life: configure (exit 2 on mistakes, before any frame), open the bus,
    run until done or signalled, and always leave the logs and close the bus."""
    quiet_python_can()
    cfg = config_guard(configure)
    codec = config_guard(lambda: load_codec(cfg.dbc or None))
    check_operator_key(getattr(cfg, "key_file", ""))
    check_run_dir(getattr(args, "run_dir", None))
    check_bus_or_exit(args)
    early: list[int] = []  # a stop asked for while the node is still being built
    on_stop_signals(lambda signum, *_: early.append(signum))
    node: N = config_guard(lambda: make_node(cfg, codec, open_bus_or_exit(args)))
    on_stop_signals(node.stop)
    if early:
        node.stop()  # honoured at once: the loop ends before its first cycle
    try:
        node.run()
    finally:
        if getattr(args, "run_dir", None):
            node.save(args.run_dir)
        node.bus.shutdown()
    return node


def run_node(parser: argparse.ArgumentParser, argv: list[str] | None,
             configure: Callable[[argparse.Namespace], C],
             make_node: Callable[[argparse.Namespace, C, Codec, can.BusABC], N]) -> N:
    """A node's ``main``: its flags parsed, then ``serve`` with them."""
    args = parser.parse_args(argv)
    return serve(args, lambda: configure(args),
                 lambda cfg, codec, bus: make_node(args, cfg, codec, bus))
