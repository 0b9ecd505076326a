"""controller_summary.json: what one controller run did, built from the node's parts.

Read after the run (never in a cycle): the timing log's columns, the supervisor's states,
refusals and events, the I/O's frame counts, the guards' worst values and the config.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from controller.config import ControllerConfig
from controller.contract import ControllerIO
from controller.core import ControllerCore
from controller.laws import by_wire_id
from controller.records import ControllerRecords
from controller.supervisor import LagMeter, MotionGuard, StallLog, Supervisor
from uwarm_common.config import to_dict
from uwarm_common.protocol import Refusal
from uwarm_common.runlog import RecordLog
from uwarm_common.runner import Runner
from uwarm_common.timing import CpuMeter, histogram, percentiles


class SummaryHook(Protocol):
    def summary(self) -> dict[str, Any]: ...


class Summarised(Protocol):
    """What the summary reads of the node (controller.node.ControllerNode)."""

    cfg: ControllerConfig
    sup: Supervisor
    records: ControllerRecords
    hw: ControllerIO
    runner: Runner
    core: ControllerCore
    stalls: StallLog
    lag: LagMeter
    motion: MotionGuard
    cpu: CpuMeter
    setup_error: str
    stop_reason: str
    realtime_report: dict[str, str]
    phase_lock: bool
    origin_ns: int

    @property
    def xcp(self) -> SummaryHook | None: ...


def timing_summary(timing: RecordLog) -> tuple[dict[str, Any], int]:
    """The cycle times' percentiles, and the cycles without fresh feedback."""
    col = timing.column
    table = timing.table()
    fresh = col("feedback_counter") >= 0 if table.size else np.array([], dtype=bool)
    times = {name: percentiles(col(f"{column}_us")) for name, column in (
        ("wake_lateness", "lateness"), ("period", "period"), ("exec", "exec"),
        ("read", "read"), ("update", "update"), ("write", "write"))}
    times["feedback_age"] = percentiles(col("feedback_age_us")[fresh]) if table.size \
        else {"n": 0}
    return times, int(np.sum(~fresh)) if table.size else 0


def controller_summary(node: Summarised) -> dict[str, Any]:
    cfg, sup, records = node.cfg, node.sup, node.records
    law = by_wire_id(sup.law)
    io = node.hw.summary()
    times, stale_cycles = timing_summary(records.timing)
    return {
        "role": "controller",
        "mode": "lockstep" if cfg.lockstep else "realtime",
        "profile": io["profile"],
        "secured_fd": io["profile"] == "dbc" and io["secured_fd"],
        "setup_error": node.setup_error,
        "rate_hz": cfg.rate_hz,
        "law": law.name if law else str(sup.law),
        "cycles": node.runner.cycles,
        "overruns_missed_cycles": node.runner.missed,
        "final_state": sup.state.name,
        "fault": sup.fault.name,
        "stop_reason": node.stop_reason,
        "refusals": {r.name: n for r, n in zip(Refusal, sup.refusals, strict=True) if n},
        "realtime": node.realtime_report,
        "cpu_percent_of_one_core": round(node.cpu.percent(), 1),
        "phase_lock": node.phase_lock,
        "timing_us": times,
        "wake_lateness_histogram": histogram(records.timing.column("lateness_us")),
        "frames": io["frames"] | {"cycles_without_fresh_feedback": stale_cycles},
        "lyapunov": {"checked": node.core.ws.lyapunov_checked,
                     "violations": node.core.ws.lyapunov_violations},
        "samples_spanning_more_periods_than_counted": io["clock_corrected"],
        # did I run? (our own stalls) / was the plant silent, lagging? / sane motion?
        "origin_ns": node.origin_ns,
        "stalls": node.stalls.summary(node.origin_ns),
        "plant_lagging_frames": node.lag.frames,
        "plant_lagging_periods": node.lag.periods,
        "resumes_after_gap": node.core.resume.resumes,
        "motion": {"worst_error_rad": round(node.motion.worst_error, 6),
                   "longest_saturation_ms": node.motion.worst_saturated * 1e3 / cfg.rate_hz},
        "limits": {name: getattr(cfg, name) for name in (
            "feedback_timeout_periods", "stall_limit_ms", "max_tracking_error_rad",
            "max_saturation_ms", "max_approach_s", "resume_gap_periods",
            "plant_lag_limit_ms_per_s")},
        "log_rows_dropped": records.dropped,
        "log_error": records.error,
        "events": sup.events,  # every state change; refusals: a bounded share
        "events_not_logged": sup.events_not_logged,
        "config": to_dict(cfg),
        "xcp": node.xcp.summary() if node.xcp is not None else None,
    }
