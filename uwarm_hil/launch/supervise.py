"""Watching a run: the plant started once the controller is on the bus, then every end
condition (a node exited, FAULT/ESTOP, no ACTIVE in time, a hung lockstep, the duration)."""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from uwarm_common.cia402_pdo import SYNC_ID
from uwarm_hil.bus.monitor import LiveMonitor
from uwarm_hil.launch.processes import start, wait_until

STARTUP_TIMEOUT_S = 60.0  # imports, DBC compile and the first exchange on a loaded VM
# A lockstep run is not timed (the plant steps when the controller answers; under an emulator
# a cycle took 70 ms): it has hung only when no cycle has passed for this long.
LOCKSTEP_STALL_S = 60.0


@dataclass
class Outcome:
    problems: list[str] = field(default_factory=list)
    signal_name: str | None = None
    active_s: float = 0.0
    reached_active: bool = False
    duration_done: bool = False


def supervise(args: argparse.Namespace, monitor: LiveMonitor, ctrl: subprocess.Popen[bytes],
              run_dir: Path, plant_argv: list[str], received: list[int], outcome: Outcome,
              t0: float) -> subprocess.Popen[bytes] | None:
    """Start the plant once the controller is on the bus, then watch until the run ends."""
    plant = _start_plant(args, monitor, ctrl, run_dir, plant_argv, received, outcome)
    if plant is not None:
        _watch(args, monitor, ctrl, plant, run_dir, received, outcome, t0)
    return plant


def _start_plant(args: argparse.Namespace, monitor: LiveMonitor, ctrl: subprocess.Popen[bytes],
                 run_dir: Path, plant_argv: list[str], received: list[int], outcome: Outcome
                 ) -> subprocess.Popen[bytes] | None:
    """The plant, once the controller's status is on the bus (None: it never came)."""
    status_id = monitor.codec["CONTROLLER_STATUS"].frame_id
    wait_until(lambda: monitor.counts.get(status_id, 0) > 0 or ctrl.poll() is not None
               or bool(received), args.startup_timeout)
    if received:
        return None
    if ctrl.poll() is not None:
        outcome.problems.append(f"controller exited during start-up (exit {ctrl.returncode}; "
                                "see controller.log)")
        return None
    if monitor.counts.get(status_id, 0) == 0:
        outcome.problems.append(f"no controller status on the bus within "
                                f"{args.startup_timeout:g} s (--startup-timeout)")
        return None
    return start("plant_emulator.cli", plant_argv, run_dir / "plant.log")


def _watch(args: argparse.Namespace, monitor: LiveMonitor, ctrl: subprocess.Popen[bytes],
           plant: subprocess.Popen[bytes], run_dir: Path, received: list[int], outcome: Outcome,
           t0: float) -> None:
    """Until the run ends: its duration, a signal, or a problem (into ``outcome``)."""
    startup_end = t0 + args.startup_timeout
    tty = sys.stderr.isatty()
    next_line = 0.0
    active_since: float | None = None
    run_end = float("inf")
    # the frame the controller sends once a cycle: SYNC in the CiA 402 profile
    cycle_id = SYNC_ID if args.profile == "cia402" else monitor.codec["TORQUE_COMMAND"].frame_id
    cycles, last_cycle = 0, time.monotonic()
    while not received:
        now = time.monotonic()
        if monitor.counts.get(cycle_id, 0) != cycles:
            cycles, last_cycle = monitor.counts.get(cycle_id, 0), now
        for proc, name in ((ctrl, "controller"), (plant, "plant")):
            if proc.poll() is not None and not (args.lockstep and name == "plant"):
                outcome.problems.append(f"{name} exited during the run (exit "
                                        f"{proc.returncode}; see {name}.log)")
        if outcome.problems:
            break
        if args.lockstep and active_since is not None and \
                plant_finished(run_dir, time.time() - (now - t0)):
            # the plant has stepped its duration and is exiting: a controller that faults
            # now (no feedback for 1 s on a loaded machine) faults after the run; the plant
            # is let exit on its own (a SIGTERM in its teardown would be its exit code)
            with contextlib.suppress(subprocess.TimeoutExpired):
                plant.wait(timeout=60)
            outcome.duration_done = plant.returncode == 0
            if plant.returncode not in (0, None):
                outcome.problems.append(f"plant exited with {plant.returncode} (see plant.log)")
            break
        state = monitor.state
        if state in ("FAULT", "ESTOP"):
            outcome.problems.append(f"controller went {state} during the run")
            break
        if active_since is None:
            if state == "ACTIVE":
                active_since = last_cycle = now
                outcome.reached_active = True
                if not args.lockstep:
                    run_end = now + args.duration
            elif now > startup_end:
                outcome.problems.append(f"controller not ACTIVE within {args.startup_timeout:g}"
                                        f" s (--startup-timeout); last state {state}")
                break
        elif state != "ACTIVE" and not args.lockstep:
            outcome.problems.append(f"controller left ACTIVE ({state}) before the end")
            break
        if args.lockstep and plant.poll() is not None:
            outcome.duration_done = plant.returncode == 0
            if plant.returncode != 0:
                outcome.problems.append(f"plant exited with {plant.returncode} (see plant.log)")
            break
        if args.lockstep and active_since is not None and \
                now - last_cycle >= args.lockstep_timeout:
            outcome.problems.append(f"lockstep run hung: no cycle for {args.lockstep_timeout:g}"
                                    f" s (--lockstep-timeout; {cycles} frames 0x{cycle_id:03X} "
                                    "so far)")
            break
        if now >= run_end:
            outcome.duration_done = True
            break
        if not args.quiet and now >= next_line:
            line = monitor.line(now - t0)  # a live line on a terminal; every 2 s into a file
            sys.stderr.write(line if tty else line.lstrip("\r") + "\n")
            sys.stderr.flush()
            next_line = now + (0.25 if tty else 2.0)
        time.sleep(0.01)
    if active_since is not None:
        outcome.active_s = time.monotonic() - active_since


def plant_finished(run_dir: Path, since: float) -> bool:
    """The plant wrote its summary (after ``since``, wall clock: not a previous run's in the
    same folder) with its duration reached: in lockstep the run is done."""
    path = run_dir / "plant_summary.json"
    try:
        if path.stat().st_mtime < since:
            return False
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return bool(data.get("stop_reason") == "duration reached")
