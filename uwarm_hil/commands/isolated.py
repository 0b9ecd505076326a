"""``uwarm-hil isolated -- CMD ...``: run a command tree on the isolated loopback bus.

A fresh private network namespace holding only ``lo`` (multicast on, 224.0.0.0/4 routed to
it), so python-can's udp_multicast bus connects processes without touching any network.
Inside, use ``-i udp_multicast`` (the group defaults to 239.74.163.2, hop limit 0).
"""

from __future__ import annotations

import argparse
import sys

from uwarm_common.netns import NamespaceError, call_forwarding, isolated_command


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("cmd", nargs=argparse.REMAINDER,
                   help="the command (after --); none: an interactive shell")


def main(args: argparse.Namespace) -> int:
    # only the first "--" is ours: the command may have its own (`... -- sh -c 'x' -- y`)
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else list(args.cmd)
    if not cmd:
        cmd = ["sh"]
    try:
        return call_forwarding(isolated_command(cmd))
    except NamespaceError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
