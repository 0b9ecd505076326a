"""The plant-emulator process, wired: read -> step the arm -> write -> record, over a bus
profile's plant I/O (``hardware.contract.PlantIO``: DBC or CiA 402) and the runner.  Real
time: one RK4 substep per tick (``stepping``: missed deadlines, stalls), a period's state
reported when the I/O says; lockstep: the I/O's ``poll`` makes a period due, then the arm
advances one and the I/O replies."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from plant_emulator.hardware.cia402 import Cia402Options, Cia402PlantIO
from plant_emulator.hardware.contract import PlantIO
from plant_emulator.hardware.dbc import DbcPlantIO
from plant_emulator.lockstep import LockstepFace
from plant_emulator.logs import PlantLogs, PlantSample, summary
from plant_emulator.node_config import PlantNodeConfig
from plant_emulator.physics.arm import Plant
from plant_emulator.stepping import ArmClock
from uwarm_common.codec import Codec
from uwarm_common.runlog import save_outputs
from uwarm_common.runner import CycleTimes, Runner, RunnerNode
from uwarm_common.timing import CpuMeter, now_ns, sleep_until


class PlantNode(RunnerNode):
    def __init__(self, cfg: PlantNodeConfig, bus: can.BusABC, codec: Codec | None = None,
                 clock: Callable[[], int] = now_ns,
                 sleep: Callable[[int, int], None] = sleep_until,
                 run_dir: str | Path | None = None, frame_key: bytes | None = None,
                 cia402: Cia402Options | None = None) -> None:
        """``frame_key``: the secured CAN FD profile's key; ``cia402``: two CiA 402 drives
        instead of the DBC's profile.  The logs' files appear once the I/O is up."""
        self.cfg, self.clock, self.bus = cfg, clock, bus
        self.io: PlantIO = DbcPlantIO(cfg, bus, codec, clock, frame_key) if cia402 is None \
            else Cia402PlantIO(cfg, bus, cia402, codec, clock)
        p = cfg.plant
        self.plant = Plant(p, self.io.counts_per_rev)
        self.arm = ArmClock(self.plant, cfg.lag_freeze_ms, clock)
        self.logs = PlantLogs(run_dir, round(max(cfg.duration_s, cfg.log_room_s) * p.rate_hz))
        self.io.attach(self.arm, self.logs)
        self.substeps = p.substeps
        spin = cfg.realtime.spin_us * 1000 if cfg.realtime.enabled else 0
        every = 1 if self.io.spin_every_substep else p.substeps
        self.runner = Runner(round(1e9 * p.period) // p.substeps, clock=clock, sleep=sleep,
                             spin_ns=spin, spin_every=every)
        self.steps_wanted = round(cfg.duration_s * p.rate_hz) if cfg.duration_s > 0 else -1
        self.log, self.sample = self.logs.trace, PlantSample()
        self.phase_ns = self.rejected = 0
        self.fault = self.reported = self.advanced = False  # advanced: lockstep, this period
        self.cpu = CpuMeter()
        self.realtime_report: dict[str, str] = {}
        self.stop_reason = ""

    def _diverged(self) -> None:
        self.fault = True
        self.stop_reason = self.arm.error
        self.runner.stop()

    # ------------------------------------------------------------------ real time
    def read(self, now: int) -> None:
        r = self.runner  # CiA 402: a stall of ours caught up or frozen before the frames
        late = self.arm.own_stall(now - r.times.deadline, r.period_ns, self.io.torques) \
            if self.io.stall_at_wake else 0
        self.rejected += self.io.read(now, r.times.index % self.substeps == 0, late)

    def update(self, now: int) -> None:
        self.io.update(now)

    def write(self, now: int) -> None:
        self.reported = self.io.write(now)
        if self.reported:
            self.arm.gaps.sent(now, self.plant.t)

    def record(self, c: CycleTimes) -> None:
        if self.reported:
            self.logs.fill(self.sample, self.plant, self.io, (c.wake - c.deadline) * 1e-3,
                           self.rejected)
            self.log.append(self.sample)
            self.rejected = 0

    def after(self, now: int) -> None:
        if not self.arm.substep(self.io.torques()):
            self._diverged()

    def skipped(self, periods: int) -> None:
        """Substeps whose deadlines passed (``ArmClock.catch_up``: a short miss integrated,
        ``lag_freeze_ms`` or more not simulated but counted and flagged)."""
        self.io.skipped(periods, self.runner.period_ns)
        if not self.arm.catch_up_rest(periods, self.io.torques):
            self._diverged()

    # ------------------------------------------------------------------ lockstep
    def lockstep_update(self, now: int) -> None:
        self.advanced = self.io.step_due()
        if self.advanced:
            self.logs.fill(self.sample, self.plant, self.io, 0.0, 0)
            if not self.arm.advance(self.io.torques()):
                self._diverged()

    def lockstep_record(self) -> None:
        if self.advanced:
            self.log.append(self.sample)

    def finished(self) -> bool:
        if 0 <= self.steps_wanted <= self.plant.steps:
            self.stop_reason = self.stop_reason or "duration reached"
            return True
        error = self.logs.error()
        if error:
            self.stop_reason = f"log: {error}"
            return True
        return False

    # ------------------------------------------------------------------ life
    lockstep_timeout = 0.01

    def prepare(self) -> bool:
        self.io.start(self.cfg.lockstep)
        return True

    def start_realtime(self) -> None:
        self.arm.lag.origin_ns = self.clock()

    def lockstep_task(self) -> LockstepFace:
        return LockstepFace(self)

    def finish(self) -> None:
        self.io.stop()

    # ------------------------------------------------------------------ results
    def summary(self) -> dict[str, Any]:
        p, arm = self.cfg.plant, self.arm  # the keys both profiles have, placed by the I/O
        return summary(self.cfg, self.plant, self.logs, self.stop_reason, self.realtime_report,
                       self.cpu, self.io.summary({
                           "missed_substeps": self.runner.missed,
                           "skipped_periods": arm.skipped_periods,
                           "realtime_kept": arm.realtime_kept(),
                           "faults_active": self.cfg.faults.active_names(
                               p.encoder_noise_counts, p.torque_limit > 0, p.current.active)}))

    def save(self, run_dir: str | Path) -> None:
        """The CSVs, then the summary; never raises (a full disk: see runlog.save_outputs)."""
        save_outputs(run_dir, self.logs.file_logs, "plant_summary.json", self.summary)

