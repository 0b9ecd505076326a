"""Which bus the demo runs on: one named on the command line, vcan0, or the isolated
namespace's; never the one ~/.canrc or CAN_* would pick (it may be a real arm's)."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

import can

from uwarm_common.bus import ISOLATED_GROUP, config_from_namespace, vcan_exists
from uwarm_common.netns import is_isolated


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
