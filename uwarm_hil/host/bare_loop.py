"""A bare SCHED_FIFO loop beside every real-time run: what this host does to a wake-up,
measured in the same seconds as the run (issue 21: "wake lateness p99 within 2x the bare
loop's").

The loop sleeps to absolute 1 ms deadlines at the controller's priority and does nothing
else: no spin tail (a spinning reference would cost a tenth of a CPU and compete with the
pair it measures), no bus, no law.  Its lateness is the floor the host sets; the
controller's own lateness above it is ours (its spin tail should bring it *below*).  Its
arrays are preallocated for the run's length; it stops on SIGTERM, or when they are full.
A process of its own (``python -m uwarm_hil.host.bare_loop``), not a thread of the launcher: the
launcher's threads would add their GIL waits to what it measures.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np

from uwarm_common.timing import now_ns, sleep_until
from uwarm_hil.launch.processes import terminate

PERIOD_NS = 1_000_000
MAX_WAKES = 1_200_000  # 20 minutes at 1 kHz (10 MB)


class BareLoop:
    def __init__(self, seconds: float, priority: int) -> None:
        self.n = max(1, min(MAX_WAKES, int(seconds * 1e9 / PERIOD_NS)))
        self.priority = priority
        self.late = np.zeros(self.n, dtype=np.int64)
        self.index = np.zeros(self.n, dtype=np.int64)
        self.count = 0
        self.missed = 0
        self.scheduling = "not started"
        self._stop = threading.Event()

    def _run(self) -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
            self.scheduling = f"SCHED_FIFO {self.priority}"
        except OSError as exc:
            self.scheduling = f"normal priority (SCHED_FIFO refused: {exc.strerror})"
        start = now_ns() + PERIOD_NS
        k = i = 0
        while i < self.n and not self._stop.is_set():
            deadline = start + k * PERIOD_NS
            sleep_until(deadline, 0)
            late = now_ns() - deadline
            self.late[i], self.index[i] = late, k
            i += 1
            if late >= PERIOD_NS:  # the deadlines a stall took are skipped, as the runner does
                self.missed += late // PERIOD_NS
                k += late // PERIOD_NS
            k += 1
        self.count = i
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))

    def stop(self) -> dict[str, Any]:
        """Summarise (after ``_run``): lateness percentiles (us), missed deadlines."""
        from uwarm_hil.host.doctor import lateness_summary

        out: dict[str, Any] = {"scheduling": self.scheduling, "spin_us": 0,
                               "missed_deadlines": int(self.missed)}
        out |= lateness_summary(self.late[:self.count], self.index[:self.count])
        out.pop("stalls", None)
        return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="a bare SCHED_FIFO 1 kHz loop; JSON on SIGTERM")
    p.add_argument("--seconds", type=float, required=True)
    p.add_argument("--priority", type=int, required=True)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args(argv)
    loop = BareLoop(a.seconds, a.priority)
    signal.signal(signal.SIGTERM, lambda *_: loop._stop.set())
    a.out.write_text(json.dumps({"error": "stopped before its first wake"}))  # ready
    gc.collect()
    gc.freeze()
    gc.disable()
    loop._run()  # in the main thread: nothing else runs in this process
    a.out.write_text(json.dumps(loop.stop()))
    return 0


def start_bare_loop(seconds: float, priority: int, out: Path) -> subprocess.Popen[bytes] | None:
    """Start it beside a run, or None where it cannot start; never fails a run."""
    try:
        return subprocess.Popen([sys.executable, "-m", "uwarm_hil.host.bare_loop", "--seconds",
                                 str(seconds), "--priority", str(priority), "--out", str(out)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return None


def stop_bare_loop(proc: subprocess.Popen[bytes] | None, out: Path) -> dict[str, Any]:
    """Its figures, or why there are none."""
    if proc is None:
        return {"error": "not started"}
    if not terminate(proc, 10.0):
        return {"error": "did not stop within 10 s"}
    if proc.returncode == -signal.SIGTERM:
        return {"error": "stopped before it started (the run was shorter than its start-up)"}
    try:
        return dict(json.loads(out.read_text()))
    except (OSError, ValueError) as exc:
        return {"error": f"no figures ({type(exc).__name__})"}


if __name__ == "__main__":
    sys.exit(main())
