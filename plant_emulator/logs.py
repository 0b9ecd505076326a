"""What the plant node records: one trace row per period (plant_trace.csv), the encoder ->
torque latencies, and the files a profile adds (``file_log``); kept in partial files in the
run folder while running, saved as CSVs at the end; and the summary's common keys."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

from plant_emulator.node_config import PlantNodeConfig
from plant_emulator.physics.arm import Plant
from uwarm_common.config import to_dict
from uwarm_common.runlog import PARTIAL_SUFFIX, RecordLog, log_row, record_fields
from uwarm_common.timing import CpuMeter, percentiles

PlantSample = log_row(
    "PlantSample", "t step q1 q2 qd1 qd2 tau1 tau2 enable watchdog latency_us lateness_us "
    "rejected", "One row of plant_trace.csv per period.", __name__)
Latency = log_row("Latency", "latency_us", "One encoder -> torque latency sample.", __name__)


class Drives(Protocol):
    def torques(self) -> Sequence[float]: ...
    def drives_enabled(self) -> bool: ...
    def watchdog_tripped(self) -> bool: ...


class PlantLogs:
    def __init__(self, run_dir: str | Path | None, expected_rows: int = 0) -> None:
        """``expected_rows``: periods the run is expected to log (room made now, before the
        loop: ``RecordLog``'s, capped there)."""
        self.run_dir = Path(run_dir) if run_dir else None
        self.expected_rows = expected_rows
        self.file_logs: dict[str, RecordLog] = {}  # stem -> log written to stem.csv
        self.trace = self.file_log("plant_trace", PlantSample)
        self.latency = RecordLog(record_fields(Latency), expected_rows=expected_rows)
        self.last_latency_us = math.nan
        self._latency_row = Latency()

    def file_log(self, stem: str, row: type) -> RecordLog:
        """A log kept in a partial file in the run folder while running, saved as stem.csv."""
        d = self.run_dir
        log = RecordLog(record_fields(row), d / f"{stem}{PARTIAL_SUFFIX}" if d else None,
                        expected_rows=self.expected_rows)
        self.file_logs[stem] = log
        return log

    def fill(self, s: Any, p: Plant, drives: Drives, lateness_us: float,
             rejected: int) -> None:
        """A trace row of the arm and its drives now."""
        x, tau = p.x, drives.torques()
        s.t, s.step = p.t, p.steps
        s.q1, s.q2, s.qd1, s.qd2 = x[0], x[1], x[2], x[3]
        s.tau1, s.tau2 = tau[0], tau[1]
        s.enable = 1 if drives.drives_enabled() else 0
        s.watchdog = 1 if drives.watchdog_tripped() else 0
        s.latency_us = self.last_latency_us
        s.lateness_us = lateness_us
        s.rejected = rejected

    def latency_us(self, us: float) -> None:
        """One encoder -> torque latency (it also goes into the next trace rows)."""
        self.last_latency_us = self._latency_row.latency_us = us
        self.latency.append(self._latency_row)

    def error(self) -> str | None:
        error = None
        for log in self.file_logs.values():
            error = error or log.error
        return error

    def dropped(self) -> int:
        return self.latency.dropped + sum(log.dropped for log in self.file_logs.values())


def summary(cfg: PlantNodeConfig, plant: Plant, logs: PlantLogs, stop_reason: str,
            realtime: dict[str, str], cpu: CpuMeter,
            parts: tuple[dict[str, Any], dict[str, Any], dict[str, Any]]) -> dict[str, Any]:
    """plant_summary.json: the keys both profiles have around the profile's ``parts``
    (``PlantIO.summary``: the keys right after ``role``, the body, the config's extras)."""
    profile, body, config = parts
    return {
        "role": "plant",
        **profile,
        "mode": "lockstep" if cfg.lockstep else "realtime",
        "model": cfg.plant.model,
        "steps": plant.steps,
        "sim_time_s": plant.t,
        "stop_reason": stop_reason,
        "encoder_to_torque_latency_us": percentiles(logs.latency.column("latency_us")),
        "wake_lateness_us": percentiles(logs.trace.column("lateness_us")),
        **body,
        "realtime": realtime,
        "cpu_percent_of_one_core": round(cpu.percent(), 1),
        "log_rows_dropped": logs.dropped(),
        "log_error": logs.error(),
        "config": to_dict(cfg) | config,
    }
