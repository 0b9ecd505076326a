"""The isolated loopback bus: a private network namespace that holds nothing but ``lo``.

python-can's ``udp_multicast`` interface is the only cross-process virtual bus on machines
without SocketCAN.  Outside a private namespace it would join multicast groups on the real
network, so this module refuses to let it open anywhere else, and gives the way to run a
command tree inside such a namespace (``unshare --net``, or an unprivileged user namespace).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import signal
import socket
import subprocess
import sys
from collections.abc import Callable, Sequence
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
    # --pid --fork --kill-child: our init (uwarm_common.nsinit) is the namespace's PID 1,
    # so nothing started inside outlives the command, and unshare's death kills it
    own_pid = ("--pid", "--fork", "--kill-child")
    candidates: list[tuple[str, ...]] = []
    if os.geteuid() == 0:
        candidates.append(("unshare", "--net", *own_pid))
    candidates.append(("unshare", "--user", "--map-root-user", "--net", *own_pid))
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
    return [*prefix, sys.executable, "-m", "uwarm_common.nsinit", *argv]


def run_isolated(argv: Sequence[str], **kwargs: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(isolated_command(argv), text=True, **kwargs)  # type: ignore[call-overload]


PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """In a child after fork (``preexec_fn``): get ``sig`` when the parent dies, and stand in
    a process group of its own (a terminal's Ctrl-C reaches only the parent, which stops
    its children in order)."""
    os.setpgid(0, 0)
    _libc.prctl(PR_SET_PDEATHSIG, sig, 0, 0, 0)


_libc = ctypes.CDLL(None, use_errno=True)  # resolved before any fork


def call_forwarding(argv: Sequence[str],
                    started: Callable[[int], object] | None = None) -> int:
    """Run ``argv`` (an ``isolated_command``) to its end; SIGINT/SIGTERM/SIGHUP here are
    passed to the namespace's init (unshare itself ignores them), and the whole namespace
    dies with this process.  ``started(pid)``: called with unshare's PID once it runs (its
    /proc/PID/ns/net is the namespace's, once it has unshared)."""
    proc = subprocess.Popen(list(argv), preexec_fn=lambda: _libc.prctl(
        PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0))
    if started is not None:
        started(proc.pid)

    def forward(signum: int, _frame: object) -> None:
        for pid in [*_children(proc.pid), proc.pid]:  # init first: unshare ignores them
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signum)

    old = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        code = proc.wait()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 128 - code if code < 0 else code


def _children(pid: int) -> list[int]:
    """PIDs whose parent is ``pid`` (from /proc: no /proc/PID/task/*/children here)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as fh:
                stat = fh.read()
        except OSError:
            continue
        fields = stat[stat.rfind(b")") + 2:].split()
        if len(fields) > 1 and int(fields[1]) == pid:
            found.append(int(entry))
    return found
