"""What every console script shares: bus flags, config errors -> exit 2, signal handling."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable
from typing import Any, Protocol, TypeVar

import can

from uwarm_common.bus import add_bus_arguments, config_from_namespace, open_bus
from uwarm_common.codec import Codec, DbcError, load_codec
from uwarm_common.config import ConfigError
from uwarm_common.netns import NamespaceError

EXIT_CONFIG = 2


def parser_with_bus(prog: str, description: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_bus_arguments(parser)
    return parser


def add_role_arguments(parser: argparse.ArgumentParser, duration_help: str) -> None:
    """The flags both roles take, beyond python-can's bus flags."""
    parser.add_argument("--config", help="TOML configuration (see the *.example.toml files)")
    parser.add_argument("--dbc", help="DBC file (default: the packaged dbc/uwarm.dbc)")
    parser.add_argument("--duration", type=float, help=duration_help)
    parser.add_argument("--lockstep", action="store_true",
                        help="one period per exchange of frames (repeatable, faster than real "
                             "time)")
    parser.add_argument("--no-realtime", action="store_true",
                        help="do not ask for SCHED_FIFO, mlockall, gc freeze")
    parser.add_argument("--run-dir", help="write the logs and the summary here on exit")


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
    return changes


def open_bus_or_exit(namespace: argparse.Namespace) -> can.BusABC:
    try:
        return open_bus(config_from_namespace(namespace))
    except (NamespaceError, can.CanError, OSError, ValueError) as exc:
        fail(f"cannot open the CAN bus: {exc}")
    raise AssertionError  # unreachable


def fail(message: str, code: int = EXIT_CONFIG) -> None:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(code)


def config_guard(build: Callable[[], Any]) -> Any:
    """Run a configure step; a config or DBC mistake exits 2 before any frame is sent."""
    try:
        return build()
    except (ConfigError, DbcError) as exc:
        fail(str(exc))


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


def serve(args: argparse.Namespace, configure: Callable[[], C],
          make_node: Callable[[C, Codec, can.BusABC], N]) -> N:
    """A role's whole life: configure (exit 2 on mistakes, before any frame), open the bus,
    run until done or signalled, and always leave the logs and close the bus."""
    cfg = config_guard(configure)
    codec = config_guard(lambda: load_codec(cfg.dbc or None))
    node: N = config_guard(lambda: make_node(cfg, codec, open_bus_or_exit(args)))
    on_stop_signals(node.stop)
    try:
        node.run()
    finally:
        if getattr(args, "run_dir", None):
            node.save(args.run_dir)
        node.bus.shutdown()
    return node
