"""``run --live`` without a bus: the inner launcher runs in the namespace, the console here
(where the browser is), reading the namespace's bus."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uwarm_hil.launch.survivor import run_inner_launcher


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
            console_summary_line(run_dir)


def console_summary_line(run_dir: Path) -> None:
    from uwarm_hil.console.launch import console_line

    line = console_line(run_dir / "console.json")
    if line:
        print(line, file=sys.stderr)
