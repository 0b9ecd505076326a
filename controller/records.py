"""What the controller node writes down: one row per cycle, one per law step, every frame.

- ``controller_timing.csv`` (``ControllerCycle``): every cycle, the runner's times and what
  the cycle saw (the feedback's age and counter, frames rejected, the state);
- ``controller_trace.csv`` (``ControllerSample``): every cycle the law stepped on fresh
  feedback (angles, estimate, reference, torques, sliding surfaces, fuzzy gains);
- ``controller_torque_tx.csv`` (``FrameBytes``): every torque frame sent, byte-exact (the
  plant logs those it accepted), appended by the I/O before the frame is on the bus.

Rows are preallocated and refilled, so a cycle allocates nothing here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from controller.contract import Sample
from controller.core import ControllerCore
from uwarm_common.runlog import (
    PARTIAL_SUFFIX,
    FrameBytes,
    RecordLog,
    log_row,
    record_fields,
    save_outputs,
)
from uwarm_common.runner import CycleTimes

NAN = math.nan

ControllerCycle = log_row(
    "ControllerCycle", "cycle deadline_ns wake_ns lateness_us period_us read_us update_us "
    "write_us exec_us feedback_age_us feedback_counter missed rejected state",
    "One row of controller_timing.csv per cycle.", __name__)
ControllerSample = log_row(
    "ControllerSample", "t cycle q1 q2 qd1 qd2 q1d q2d tau1 tau2 s1 s2 kfuzz1 kfuzz2 state",
    "One row of controller_trace.csv per cycle the law stepped on fresh feedback.", __name__)


class ControllerRecords:
    """The node's three logs (in memory; written to ``run_dir`` as they fill, if given)."""

    def __init__(self, run_dir: str | Path | None, expected_cycles: int = 0) -> None:
        """``expected_cycles``: the run's length, if known: its rows are made room for now."""
        d = Path(run_dir) if run_dir else None

        def log(fields: tuple[str, ...], name: str) -> RecordLog:
            return RecordLog(fields, d / f"{name}{PARTIAL_SUFFIX}" if d else None,
                             expected_rows=expected_cycles)

        self.timing = log(record_fields(ControllerCycle), "controller_timing")
        self.trace = log(record_fields(ControllerSample), "controller_trace")
        self.torque_tx = log(record_fields(FrameBytes), "controller_torque_tx")
        self.cycle_row = ControllerCycle()
        self.sample_row = ControllerSample()
        self.prev_wake = 0  # the previous cycle's wake (its period, the stall check)
        self.rejected = 0  # frames rejected since the last row

    def cycle(self, c: CycleTimes, cycles: int, last: Sample | None, fresh: Sample | None,
              state: int, stepped: ControllerCore | None) -> None:
        """The cycle's timing row (``last``: the newest sample ever, ``fresh``: this
        cycle's) and, if the law ``stepped``, its trace row (one call: the hot path)."""
        r = self.cycle_row
        r.cycle = cycles
        r.deadline_ns, r.wake_ns = c.deadline, c.wake
        r.lateness_us = (c.wake - c.deadline) * 1e-3
        r.period_us = (c.wake - self.prev_wake) * 1e-3 if self.prev_wake else NAN
        r.read_us = (c.read_done - c.wake) * 1e-3
        r.update_us = (c.update_done - c.read_done) * 1e-3
        r.write_us = (c.write_done - c.update_done) * 1e-3
        r.exec_us = (c.write_done - c.wake) * 1e-3
        r.feedback_age_us = (c.wake - last.arrival_ns) * 1e-3 if last else NAN
        r.feedback_counter = fresh.counter if fresh else -1
        r.missed = c.missed
        r.rejected = self.rejected
        r.state = state
        self.timing.append(r)
        self.rejected = 0
        self.prev_wake = c.wake
        if stepped is None:
            return
        core, s = stepped, self.sample_row
        ws = core.ws
        s.t = core.ref_time
        s.cycle = cycles
        s.q1, s.q2, s.qd1, s.qd2 = core.q[0], core.q[1], core.qd[0], core.qd[1]
        s.q1d, s.q2d = core.ref[0], core.ref[1]
        s.tau1, s.tau2 = ws.tau[0], ws.tau[1]
        s.s1, s.s2, s.kfuzz1, s.kfuzz2 = ws.s[0], ws.s[1], ws.kfuzz[0], ws.kfuzz[1]
        s.state = state
        self.trace.append(s)

    @property
    def error(self) -> str | None:
        """The first log's write error (None while all write)."""
        return self.timing.error or self.trace.error or self.torque_tx.error

    @property
    def dropped(self) -> int:
        return self.timing.dropped + self.trace.dropped + self.torque_tx.dropped

    def save(self, run_dir: str | Path, summary: Callable[[], dict[str, Any]]) -> None:
        """The CSVs, then the summary; never raises (a full disk: see runlog.save_outputs)."""
        save_outputs(run_dir, {"controller_timing": self.timing, "controller_trace": self.trace,
                               "controller_torque_tx": self.torque_tx},
                     "controller_summary.json", summary)
