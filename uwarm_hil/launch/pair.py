"""One run of the pair on an open bus: the recorder and the live monitor, the controller then
the plant, supervision, the stop order, the summary, the report and the exit status."""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from uwarm_common.bus import bus_flags
from uwarm_common.cli_support import BusConfigError, open_checked_bus
from uwarm_common.codec import Codec
from uwarm_common.netns import NamespaceError
from uwarm_common.timing import RealtimeConfig
from uwarm_hil.bus.buslog import BusRecorder, log_path, make_writer
from uwarm_hil.bus.monitor import LiveMonitor
from uwarm_hil.host.bare_loop import start_bare_loop, stop_bare_loop
from uwarm_hil.launch.cause import host_snapshot
from uwarm_hil.launch.children import keys_line, limits_line
from uwarm_hil.launch.live_console import console_summary_line
from uwarm_hil.launch.processes import start
from uwarm_hil.launch.stop import stop_nodes
from uwarm_hil.launch.supervise import Outcome, supervise

EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}
BARE_PRIORITY = RealtimeConfig().priority  # the bare reference loop runs at the nodes' default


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
        console = _start_console(args, bus_cfg, run_dir)
        if console is None:
            bus.shutdown()
            return 2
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
    return _conclude(args, run_dir, resolved, monitor, recorder, outcome, ctrl, plant, received,
                     console is not None)


def _start_console(args: argparse.Namespace, bus_cfg: dict[str, Any], run_dir: Path
                   ) -> subprocess.Popen[str] | None:
    """``--live``: the console, started on this bus (None: it did not start, said why)."""
    from uwarm_hil.console.launch import ConsoleNotStarted, start_console

    try:
        console, line = start_console(bus_flags(bus_cfg), args.live_port,
                                      run_dir / "console.json")
    except ConsoleNotStarted as exc:
        print(f"error: --live: the console did not start: {exc}", file=sys.stderr)
        return None
    print(line, file=sys.stderr, flush=True)
    return console


def _conclude(args: argparse.Namespace, run_dir: Path, resolved: dict[str, Any],
              monitor: LiveMonitor, recorder: BusRecorder, outcome: Outcome,
              ctrl: subprocess.Popen[bytes] | None, plant: subprocess.Popen[bytes] | None,
              received: list[int], console: bool) -> int:
    """The summary, its table, the report, and the exit status."""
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
    if console:
        console_summary_line(run_dir)
    # stopped by a signal: the user wants the prompt back, not plots (35 s under load)
    write_report(run_dir, "--no-report" if args.no_report else
                 f"stopped by {signal.Signals(received[0]).name}" if received else "")
    if received:
        return EXIT_SIGNAL.get(signal.Signals(received[0]), 1)
    if summary["ok"]:
        return 0
    return 3 if summary.get("host_could_not_keep_real_time") else 1
