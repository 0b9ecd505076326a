"""What both plant nodes share, the DBC profile's ``PlantNode`` and the CiA 402 drives'
``Cia402PlantNode``: the substep runner, the trace and latency logs, integration with
divergence as a stop, the real-time run, the summary's common keys and the saved files.

A subclass builds its hardware and ``plant`` before calling ``PlantNodeBase.__init__`` (the
logs' files appear only once the hardware is up) and supplies the torques the arm feels, the
drive flags of the trace and ``_run_loop``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from plant_emulator.lag import LagRecord
from uwarm_common.runlog import PARTIAL_SUFFIX, RecordLog, record_fields, save_outputs
from uwarm_common.runner import CycleTimes, Runner
from uwarm_common.timing import CpuMeter, percentiles, realtime_privileges

if TYPE_CHECKING:
    from plant_emulator.node_config import PlantNodeConfig
    from plant_emulator.plant import Plant

NAN = math.nan


@dataclass(slots=True)
class PlantSample:
    """One row of plant_trace.csv per period."""

    t: float = NAN
    step: float = NAN
    q1: float = NAN
    q2: float = NAN
    qd1: float = NAN
    qd2: float = NAN
    tau1: float = NAN
    tau2: float = NAN
    enable: float = NAN
    watchdog: float = NAN
    latency_us: float = NAN
    lateness_us: float = NAN
    rejected: float = NAN


@dataclass(slots=True)
class Latency:
    """One encoder -> torque latency sample."""

    latency_us: float = NAN


class PlantNodeBase:
    plant: Plant

    def __init__(self, cfg: PlantNodeConfig, clock: Callable[[], int],
                 sleep: Callable[[int, int], None], run_dir: str | Path | None,
                 spin_every: int) -> None:
        self.cfg = cfg
        self.clock = clock
        p = cfg.plant
        self.substeps = p.substeps
        self.sub_dt = p.period / p.substeps
        self.current_active = p.current.active
        spin = cfg.realtime.spin_us * 1000 if cfg.realtime.enabled else 0
        self.runner = Runner(round(1e9 * p.period) // p.substeps, clock=clock, sleep=sleep,
                             spin_ns=spin, spin_every=spin_every)
        self.steps_wanted = round(cfg.duration_s * p.rate_hz) if cfg.duration_s > 0 else -1
        self.run_dir = Path(run_dir) if run_dir else None
        self.file_logs: dict[str, RecordLog] = {}  # stem -> log written to stem.csv
        self.log = self._file_log("plant_trace", PlantSample)
        self.latency = RecordLog(record_fields(Latency))
        self.sample = PlantSample()
        self.latency_row = Latency()
        self.phase_ns = 0
        self.sub_index = 0  # next substep to integrate
        self.rejected = 0
        self.last_latency_us = math.nan
        self.fault = False
        self.cpu = CpuMeter()
        self.realtime_report: dict[str, str] = {}
        self.stop_reason = ""
        self.skipped_periods = 0  # periods integrated late (caught up with the held torque)
        self.lag = LagRecord()  # whole periods the emulator could not simulate (it stalled)
        self.freeze_periods = max(1, round(cfg.lag_freeze_ms * 1e-3 * p.rate_hz))
        self._handled_substeps = 0  # dealt with at the wake already (``_own_stall``)

    def _file_log(self, stem: str, row: type) -> RecordLog:
        """A log kept in a partial file in the run folder while running, saved as stem.csv."""
        d = self.run_dir
        log = RecordLog(record_fields(row), d / f"{stem}{PARTIAL_SUFFIX}" if d else None)
        self.file_logs[stem] = log
        return log

    # ------------------------------------------------------------------ the subclass's
    def torques(self) -> Sequence[float]:
        """The two joint torques the arm feels now [N m]."""
        raise NotImplementedError

    def drives_enabled(self) -> bool:
        raise NotImplementedError

    def watchdog_tripped(self) -> bool:
        raise NotImplementedError

    def _run_loop(self) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------------ the arm
    def _fill_sample(self, lateness_us: float, rejected: int) -> None:
        s, p, x = self.sample, self.plant, self.plant.x
        tau = self.torques()
        s.t, s.step = p.t, p.steps
        s.q1, s.q2, s.qd1, s.qd2 = x[0], x[1], x[2], x[3]
        s.tau1, s.tau2 = tau[0], tau[1]
        s.enable = 1 if self.drives_enabled() else 0
        s.watchdog = 1 if self.watchdog_tripped() else 0
        s.latency_us = self.last_latency_us
        s.lateness_us = lateness_us
        s.rejected = rejected

    def after(self, now: int) -> None:
        self._integrate_substep()

    def _integrate_substep(self) -> None:
        tau = self.torques()
        self.plant.substep(tau[0], tau[1], self.sub_dt)
        self.sub_index += 1
        if self.sub_index % self.substeps == 0:
            try:
                self.plant.finish_period()
            except FloatingPointError as exc:
                self._diverged(exc)

    # ------------------------------------------------------------------ our own stalls
    def _own_stall(self, now: int) -> int:
        """At the wake, before the bus is read: how long the emulator itself did not run
        (ns past this deadline).  The missed substeps are dealt with *now*, with the torque
        that was held through them: a stall of ``lag_freeze_ms`` or more frozen and flagged,
        a shorter one integrated, so the state this cycle reports is the state at this
        instant (reported first and integrated after, a miss of N periods reached the
        master as N periods of motion in one step: a kick).  The runner's ``skipped``
        (after write) then deals only with the rest."""
        late = now - self.runner.times.deadline
        period = self.runner.period_ns
        if late < period:
            return 0
        substeps = late // period
        self._catch_up(substeps)
        self._handled_substeps += substeps
        return late

    def _freeze(self, whole: int) -> None:
        """``whole`` periods not simulated: counted, flagged, and the wall grid moves on
        while the arm does not."""
        self.lag.lost(whole, self.clock(), self.plant.t)
        self.sub_index += whole * self.substeps

    def _catch_up(self, substeps: int) -> None:
        """Substeps whose deadlines passed.  A short miss: integrated with the torque held
        (the arm's time stays locked to the wall clock, as a drive holds its torque).
        ``lag_freeze_ms`` or more: whole periods not simulated — the emulator stalled (the
        host, a signal), not the arm, and integrating them open-loop would move the arm
        while nobody could see it.  Counted in ``realtime_kept``; the next frame says so."""
        whole = substeps // self.substeps
        if whole < self.freeze_periods:
            whole = 0  # a short miss: caught up, the feedback's arrival times tell it
        if whole:
            self._freeze(whole)
        for _ in range(substeps - whole * self.substeps):
            if self.sub_index % self.substeps == 0:
                self.skipped_periods += 1
            self._integrate_substep()

    def _catch_up_rest(self, substeps: int) -> None:
        """The runner's count of missed substeps, less those ``_own_stall`` dealt with."""
        handled = min(substeps, self._handled_substeps)
        self._handled_substeps = 0
        self._catch_up(substeps - handled)

    def realtime_kept(self) -> dict[str, object]:
        return self.lag.summary(self.plant.t, self.cfg.plant.period)

    def _advance(self) -> None:
        """Lockstep: one whole period with the torques held."""
        tau = self.torques()
        try:
            self.plant.advance(tau[0], tau[1])
        except FloatingPointError as exc:
            self._diverged(exc)

    def _diverged(self, exc: FloatingPointError) -> None:
        self.fault = True
        self.stop_reason = str(exc)
        self.runner.stop()

    def log_error(self) -> str | None:
        error = None
        for log in self.file_logs.values():
            error = error or log.error
        return error

    def finished(self) -> bool:
        if 0 <= self.steps_wanted <= self.plant.steps:
            self.stop_reason = self.stop_reason or "duration reached"
            return True
        error = self.log_error()
        if error:
            self.stop_reason = f"log: {error}"
            return True
        return False

    # ------------------------------------------------------------------ life
    def stop(self, *_: object) -> None:
        self.stop_reason = self.stop_reason or "stopped by signal"
        self.runner.stop()

    def run(self) -> None:
        with realtime_privileges(self.cfg.realtime) as self.realtime_report:
            self.cpu.start()
            self._run_loop()

    # ------------------------------------------------------------------ results
    def active_fault_names(self) -> list[str]:
        p = self.cfg.plant
        return self.cfg.faults.active_names(p.encoder_noise_counts, p.torque_limit > 0,
                                            self.current_active)

    def _summary(self, profile: dict[str, str], body: dict[str, Any],
                 config: dict[str, Any]) -> dict[str, Any]:
        """The keys both profiles have around ``body`` (``profile``: right after ``role``)."""
        return {
            "role": "plant",
            **profile,
            "mode": "lockstep" if self.cfg.lockstep else "realtime",
            "model": self.cfg.plant.model,
            "steps": self.plant.steps,
            "sim_time_s": self.plant.t,
            "stop_reason": self.stop_reason,
            "encoder_to_torque_latency_us": percentiles(self.latency.column("latency_us")),
            "wake_lateness_us": percentiles(self.log.column("lateness_us")),
            **body,
            "realtime": self.realtime_report,
            "cpu_percent_of_one_core": round(self.cpu.percent(), 1),
            "log_rows_dropped": self.latency.dropped + sum(log.dropped for log in
                                                           self.file_logs.values()),
            "log_error": self.log_error(),
            "config": config,
        }

    def summary(self) -> dict[str, Any]:
        raise NotImplementedError

    def save(self, run_dir: str | Path) -> None:
        """The CSVs, then the summary; never raises (a full disk: see runlog.save_outputs)."""
        save_outputs(run_dir, self.file_logs, "plant_summary.json", self.summary)


class LockstepNode(Protocol):
    def begin(self) -> None: ...
    def poll(self, timeout: float) -> bool: ...
    def lockstep_update(self, now: int) -> None: ...
    def lockstep_write(self, now: int) -> None: ...
    def lockstep_record(self) -> None: ...
    def finished(self) -> bool: ...


class LockstepFace:
    """A plant node's lockstep face for the runner: poll -> advance one period -> reply."""

    def __init__(self, node: LockstepNode) -> None:
        self.node = node

    def begin(self) -> None:
        self.node.begin()

    def poll(self, timeout: float) -> bool:
        return self.node.poll(timeout)

    def update(self, now: int) -> None:
        self.node.lockstep_update(now)

    def write(self, now: int) -> None:
        self.node.lockstep_write(now)

    def record(self, times: CycleTimes) -> None:
        self.node.lockstep_record()

    def finished(self) -> bool:
        return self.node.finished()
