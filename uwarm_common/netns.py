"""The isolated loopback bus: a private network namespace that holds nothing but ``lo``.

python-can's ``udp_multicast`` interface is the only cross-process virtual bus on machines
without SocketCAN.  Outside a private namespace it would join multicast groups on the real
network, so this module refuses to let it open anywhere else, and gives the way to run a
command tree inside such a namespace (``unshare --net``, or an unprivileged user namespace).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
from collections.abc import Sequence
from functools import cache

LOOPBACK_SETUP = (
    "ip link set lo up && ip link set lo multicast on && "
    "ip route replace 224.0.0.0/4 dev lo"
)
ENV_MARK = "UWARM_ISOLATED_NETNS"


class NamespaceError(RuntimeError):
    """The isolated bus cannot be used here (not isolated, or no way to isolate)."""


def interfaces() -> list[str]:
    """Network interfaces of *this process's* namespace (not /sys, which shows the host's)."""
    return sorted(name for _, name in socket.if_nameindex())


def is_isolated() -> bool:
    return interfaces() == ["lo"]


def require_isolated(what: str = "the udp_multicast bus") -> None:
    names = interfaces()
    if names != ["lo"]:
        raise NamespaceError(
            f"refusing to open {what}: this network namespace has interfaces {names}, "
            "not just 'lo', so multicast would reach a real network.  Run inside an isolated "
            "namespace: `uwarm-hil isolated -- COMMAND` (or `unshare --net` as root, "
            "`unshare --user --map-root-user --net` otherwise), or use socketcan/vcan0."
        )


def prepare_loopback() -> None:
    """Inside an isolated namespace: bring lo up with a multicast route (idempotent)."""
    require_isolated("the loopback multicast set-up")
    subprocess.run(["sh", "-c", LOOPBACK_SETUP], check=True, capture_output=True)


@cache
def unshare_prefix() -> tuple[str, ...] | None:
    """The ``unshare`` invocation that works here, or None when none does."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return None
    candidates: list[tuple[str, ...]] = []
    if os.geteuid() == 0:
        candidates.append(("unshare", "--net"))
    candidates.append(("unshare", "--user", "--map-root-user", "--net"))
    for prefix in candidates:
        probe = subprocess.run([*prefix, "sh", "-c", LOOPBACK_SETUP], capture_output=True)
        if probe.returncode == 0:
            return prefix
    return None


def isolated_command(argv: Sequence[str]) -> list[str]:
    """``argv`` wrapped to run in a fresh isolated namespace with loopback multicast set up."""
    prefix = unshare_prefix()
    if prefix is None:
        raise NamespaceError(
            "cannot create an isolated network namespace here: `unshare --net` and "
            "`unshare --user --map-root-user --net` both failed (unprivileged user namespaces "
            "disabled?).  Use socketcan on vcan0 instead (tools/setup_vcan.sh)."
        )
    script = f'{LOOPBACK_SETUP} && export {ENV_MARK}=1 && exec "$@"'
    return [*prefix, "sh", "-c", script, "uwarm-isolated", *argv]


def run_isolated(argv: Sequence[str], **kwargs: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(isolated_command(argv), text=True, **kwargs)  # type: ignore[call-overload]
