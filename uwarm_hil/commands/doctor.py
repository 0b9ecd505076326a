"""``uwarm-hil doctor``: how late this host wakes a 1 kHz loop, why, and what to change."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from uwarm_common.cli_support import number
from uwarm_hil.host.doctor import MAX_SECONDS, cpus_text, host_figures, report_lines

DESCRIPTION = ("How late this host wakes a 1 kHz SCHED_FIFO loop (the nodes' own), why, and "
               "what to change before a real-time run.")
RAW_DESCRIPTION = False  # --help re-wraps the description (argparse's default formatter)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=number(0.05, MAX_SECONDS, unit="s"), default=5.0,
                   help="length of the measuring loop (default 5 s)")
    p.add_argument("--priority", type=number(1, 99, integer=True), default=None,
                   help="SCHED_FIFO priority (default: the controller's)")
    p.add_argument("--spin-us", type=number(0, 500, integer=True), default=None,
                   help="spin tail before each deadline (default: the controller's)")
    p.add_argument("--cpu", type=number(-1, 4095, integer=True), default=-1,
                   help="pin the loop to this CPU (default -1: where the kernel puts it)")
    p.add_argument("--idle-poll", action="store_true",
                   help="hold /dev/cpu_dma_latency at 0 during the loop (idle CPUs poll "
                        "instead of halting)")
    p.add_argument("--json", nargs="?", const="-", default=None, metavar="FILE",
                   help="write the figures as JSON to FILE, or alone to stdout instead of "
                        "the report")


def main(args: argparse.Namespace) -> int:
    if args.cpu >= 0 and args.cpu not in os.sched_getaffinity(0):
        print(f"error: --cpu {args.cpu}: not one of this process's CPUs "
              f"({cpus_text(sorted(os.sched_getaffinity(0)))})", file=sys.stderr)
        return 2
    if args.json not in (None, "-") and not Path(args.json).parent.is_dir():
        print(f"error: --json {args.json}: no such folder", file=sys.stderr)
        return 2
    figures = host_figures(args.seconds, args.priority, args.spin_us, args.cpu,
                           args.idle_poll)
    text = json.dumps(figures, indent=2) + "\n"
    if args.json == "-":
        sys.stdout.write(text)
        return 0
    print("\n".join(report_lines(figures)))
    if args.json is not None:
        try:
            Path(args.json).write_text(text)
        except OSError as exc:
            print(f"error: cannot write {args.json}: {exc.strerror or exc}", file=sys.stderr)
            return 1
    return 0
