"""Every bus of every process comes from here, configured the python-can way.

Flags are python-can's own (``can.cli.add_bus_arguments``: -i/--interface, -c/--channel,
-b/--bitrate, --bus-kwargs ...), the same as ``can_logger``/``can_viewer``; what is not given
falls back to ``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE`` and ``~/.canrc`` through
``can.util.load_config``.  The udp_multicast interface is only opened inside an isolated
namespace, with ``hop_limit=0``.
"""

from __future__ import annotations

import argparse
import socket
import time
from collections.abc import Iterable
from typing import Any

import can
import can.cli
import can.util
from can.interfaces.udp_multicast import UdpMulticastBus

from uwarm_common.netns import require_isolated

ISOLATED_GROUP = "239.74.163.2"  # IPv4 administratively scoped; routed to lo only
ISOLATED_PORT = 43113
VIRTUAL_CHANNEL = "uwarm"


DEMO_INTERFACE_HELP = ("the CAN interface (with -c): the demo runs only on a bus named here, "
                       "on vcan0, or on its isolated loopback bus; unlike the nodes it never "
                       "falls back to ~/.canrc or $CAN_INTERFACE (they may name a real arm's "
                       "bus)")


def add_bus_arguments(parser: argparse.ArgumentParser, *, follows_config: bool = True) -> None:
    """python-can's bus flags; ``follows_config=False`` (the demo): -i says it does not fall
    back to python-can's configuration, as python-can's own help says."""
    can.cli.add_bus_arguments(parser, filter_arg=False)
    if not follows_config:
        for action in parser._actions:
            if "--interface" in action.option_strings:
                action.help = DEMO_INTERFACE_HELP


def config_from_namespace(namespace: argparse.Namespace) -> dict[str, Any]:
    """The explicit bus settings on the command line (others come from env/~/.canrc)."""
    config: dict[str, Any] = {}
    for key in ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing"):
        if key in namespace:
            config[key] = getattr(namespace, key)
    if "bus_kwargs" in namespace:
        config.update(namespace.bus_kwargs)
    return config


NAMED_FLAGS = (("interface", "-i"), ("channel", "-c"), ("bitrate", "-b"),
               ("data_bitrate", "--data-bitrate"))


def bus_flags(config: dict[str, Any]) -> list[str]:
    """The python-can flags (``can.cli.add_bus_arguments``) that reproduce ``config`` for a
    child process: -i -c -b --fd --data-bitrate --timing, everything else as --bus-kwargs."""
    flags: list[str] = []
    for key, flag in NAMED_FLAGS:
        if config.get(key) not in (None, ""):
            flags += [flag, str(config[key])]
    if config.get("fd"):
        flags.append("--fd")
    timing = config.get("timing")
    if timing is not None:
        flags += ["--timing", *(f"{k}={v}" for k, v in dict(timing).items())]
    named = {k for k, _ in NAMED_FLAGS} | {"fd", "timing"}
    extra = [f"{k}={v}" for k, v in config.items() if k not in named and v is not None]
    if extra:
        flags += ["--bus-kwargs", *extra]
    return flags


def resolve_config(config: dict[str, Any] | None = None) -> dict[str, Any]:
    """Layer explicit settings over env vars and ~/.canrc, as ``can.Bus`` would."""
    try:
        resolved: dict[str, Any] = dict(can.util.load_config(config=dict(config or {})))
    except can.CanInterfaceNotImplementedError as exc:
        raise can.CanInterfaceNotImplementedError(
            f"{exc}.  Give --interface/--channel (e.g. -i socketcan -c vcan0), set "
            "CAN_INTERFACE/CAN_CHANNEL, or write ~/.canrc.") from None
    if resolved.get("interface") == "udp_multicast":
        require_isolated()
        resolved["hop_limit"] = 0  # never past this host, whatever the config says
        if resolved.get("channel") in (None, "", "default"):
            resolved["channel"] = ISOLATED_GROUP
        resolved.setdefault("port", ISOLATED_PORT)
    if resolved.get("interface") == "virtual" and resolved.get("channel") in (None, ""):
        resolved["channel"] = VIRTUAL_CHANNEL
    return resolved


def open_bus(config: dict[str, Any] | None = None, *,
             can_filters: list[can.typechecking.CanFilter] | None = None,
             **overrides: Any) -> can.BusABC:
    """The configured bus.  ``can_filters`` (python-can's format, e.g. from ``id_filters``)
    are receive filters: SocketCAN applies them in the kernel, so a node that gives its own
    IDs is not woken by the rest of the traffic; other interfaces filter in python-can."""
    resolved = resolve_config({**(config or {}), **overrides})
    if can_filters is not None:
        resolved["can_filters"] = can_filters
    if resolved.get("interface") == "udp_multicast":
        kwargs = {k: v for k, v in resolved.items() if k not in ("interface", "context")}
        return TolerantUdpMulticastBus(**kwargs)
    bus: can.BusABC = can.Bus(**resolved)
    return bus


class TolerantUdpMulticastBus(UdpMulticastBus):
    """python-can's udp_multicast bus, except that a datagram which is not a python-can
    message (anything may send to the group) is counted and skipped instead of raising
    from ``recv`` and ending the node that called it."""

    undecodable = 0

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            try:
                return super()._recv_internal(timeout)
            except can.CanOperationError as exc:
                if not isinstance(exc.__cause__, Exception) or "unpack" not in str(exc):
                    raise
                self.undecodable += 1
                if end is not None:
                    timeout = max(0.0, end - time.monotonic())


def id_filters(frame_ids: Iterable[int]) -> list[can.typechecking.CanFilter]:
    """Exact-match receive filters for these standard (11-bit) frame IDs."""
    return [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(set(frame_ids))]


def socketcan_available() -> bool:
    """True when the kernel has AF_CAN (errno 97 here)."""
    family = getattr(socket, "AF_CAN", None)
    if family is None:
        return False
    try:
        socket.socket(family, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError:
        return False
    return True


def vcan_exists(channel: str = "vcan0") -> bool:
    return socketcan_available() and channel in {n for _, n in socket.if_nameindex()}
