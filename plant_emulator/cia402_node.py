"""The plant emulator as two CiA 402 drives: the same arm, integrator and logs as
``node.PlantNode``, behind the CANopen hardware interface.

Real time: the runner ticks at ``substeps`` times the rate and integrates one RK4 substep per
tick with the torques the drives apply.  A SYNC (read within one substep of its arrival) makes
every drive apply the RPDO latched since the previous SYNC and sample: the TPDOs carry the
state at that instant.  A drive in OPERATION_ENABLED that gets no RPDO for ``watchdog_ms``
faults (EMCY 0x8250) and zeroes its torque.

Lockstep: one period per SYNC that follows an RPDO to each drive, from the first SYNC at which
both drives are OPERATION_ENABLED on (before that the arm is held still, so step 0 is the
first enabled period; after it a drive that stops applies zero torque and time goes on).
The controller sends RPDOs, then the next SYNC; on that SYNC the drives apply the torque, the
arm advances one period with it and the TPDOs report the new state.  Frames arrive in the
order they were sent, so the sequence of states is the same on every run, and it is the DBC
profile's: x_k -> tau_k -> x_k+1.  A SYNC with no RPDO before it (the controller's start-up,
a re-sent SYNC) only re-reports the state.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from plant_emulator.cia402_hardware import SYNC, Cia402PlantHardware
from plant_emulator.node import Latency, PlantNodeConfig, PlantSample
from plant_emulator.plant import Plant
from uwarm_common import cia402
from uwarm_common.cia402_pdo import EDS_PATH, PDO_DBC_PATH
from uwarm_common.codec import Codec
from uwarm_common.config import to_dict
from uwarm_common.plain_codec import load_plain_codec
from uwarm_common.runlog import PARTIAL_SUFFIX, RecordLog, record_fields
from uwarm_common.runner import CycleTimes, Runner
from uwarm_common.secoc import operator_key
from uwarm_common.timing import (
    CpuMeter,
    now_ns,
    percentiles,
    realtime_privileges,
    sleep_until,
    write_json_atomic,
)


@dataclass(frozen=True)
class Cia402Options:
    eds: str = str(EDS_PATH)
    pdo_dbc: str = str(PDO_DBC_PATH)
    drive_fault_at_s: float = -1.0  # inject: joint 2 faults (EMCY 0x5000) at this sim time
    heartbeat_stop_at_s: float = -1.0  # inject: joint 2's heartbeat stops at this sim time


class Cia402PlantNode:
    def __init__(self, cfg: PlantNodeConfig, bus: can.BusABC, options: Cia402Options,
                 codec: Codec | None = None, clock: Callable[[], int] = now_ns,
                 sleep: Callable[[int, int], None] = sleep_until,
                 run_dir: str | Path | None = None) -> None:
        self.cfg = cfg
        self.options = options
        self.clock = clock
        self.bus = bus
        self.hw = Cia402PlantHardware(bus, load_plain_codec(options.pdo_dbc), options.eds,
                                      codec, operator_key(cfg.key_file, "plant"),
                                      cfg.faults.bus, cfg.lockstep, clock)
        self.plant = Plant(cfg.plant, self.hw.counts_per_rev)
        p = cfg.plant
        self.substeps = p.substeps
        self.sub_dt = p.period / p.substeps
        self.counts_per_rad = self.hw.counts_per_rev / (2.0 * math.pi)
        self.watchdog_ns = round(cfg.watchdog_ms * 1e6)
        self.challenge_every_ns = cfg.status_period_ms * 1_000_000
        self._challenge_ns = 0
        self.current_active = p.current.active
        spin = cfg.realtime.spin_us * 1000 if cfg.realtime.enabled else 0
        self.runner = Runner(round(1e9 * p.period) // p.substeps, clock=clock, sleep=sleep,
                             spin_ns=spin)
        self.steps_wanted = round(cfg.duration_s * p.rate_hz) if cfg.duration_s > 0 else -1
        d = Path(run_dir) if run_dir else None
        self.log = RecordLog(record_fields(PlantSample),
                             d / f"plant_trace{PARTIAL_SUFFIX}" if d else None)
        self.latency = RecordLog(record_fields(Latency))
        self.sample = PlantSample()
        self.latency_row = Latency()
        self.phase_ns = 0
        self.sync_due = False
        self.merged_syncs = 0  # SYNCs that arrived within one substep of another
        self.advanced = False
        self.started = False  # lockstep: time starts when both drives are first enabled
        self.sub_index = 0
        self.rejected = 0
        self.tpdo_sent_ns = 0
        self.last_latency_us = math.nan
        self.unanswered_syncs = 0  # enabled drives with no RPDO before a SYNC
        self.fault_injected = False
        self.heartbeat_stopped = False
        self.fault = False
        self.cpu = CpuMeter()
        self.realtime_report: dict[str, str] = {}
        self.stop_reason = ""

    # ------------------------------------------------------------------ shared
    def _on_sync(self, counter: int) -> None:
        if self.sync_due:
            self.merged_syncs += 1
        self.sync_due = True

    def _sync(self) -> None:
        """Apply the latched RPDOs (and note the TPDO -> RPDO latency of this exchange)."""
        hw = self.hw
        if hw.both_latched() and self.tpdo_sent_ns:
            self.last_latency_us = (max(hw.rpdo_ns) - self.tpdo_sent_ns) * 1e-3
            self.latency_row.latency_us = self.last_latency_us
            self.latency.append(self.latency_row)
        elif hw.drives[0].enabled or hw.drives[1].enabled:
            self.unanswered_syncs += 1
        hw.apply_sync()

    def _inject(self) -> None:
        t, o = self.plant.t, self.options
        if 0 <= o.drive_fault_at_s <= t and not self.fault_injected:
            self.fault_injected = True
            self.hw.fault(1, cia402.EMCY_DRIVE_FAULT)
        if 0 <= o.heartbeat_stop_at_s <= t and not self.heartbeat_stopped:
            self.heartbeat_stopped = True
            self.hw.stop_heartbeat(1)

    def _send_tpdos(self) -> None:
        x, cpr = self.plant.x, self.counts_per_rad
        self.hw.write_tpdos(self.plant.encoder_counts(), (x[2] * cpr, x[3] * cpr))
        self.tpdo_sent_ns = self.clock()

    def _fill_sample(self, lateness_us: float, rejected: int) -> None:
        s, p, x = self.sample, self.plant, self.plant.x
        tau = self.hw.torques()
        s.t, s.step = p.t, p.steps
        s.q1, s.q2, s.qd1, s.qd2 = x[0], x[1], x[2], x[3]
        s.tau1, s.tau2 = tau
        s.enable = 1 if self.hw.drives[0].enabled and self.hw.drives[1].enabled else 0
        s.watchdog = 1 if any(d.fault_code == 0x8250 for d in self.hw.drives) else 0
        s.latency_us = self.last_latency_us
        s.lateness_us = lateness_us
        s.rejected = rejected

    # ------------------------------------------------------------------ real time
    def read(self, now: int) -> None:
        self.hw.release_delayed(now)
        self.rejected += self.hw.read(self._on_sync)

    def update(self, now: int) -> None:
        self._inject()
        if self.sync_due:
            self._sync()
        self.hw.check_watchdog(now, self.watchdog_ns)

    def write(self, now: int) -> None:
        if self.sync_due:
            self._send_tpdos()
        self._challenge(now)

    def _challenge(self, now: int) -> None:
        """PLANT_CHALLENGE every status period (the operator's RESET answers its nonce)."""
        if now - self._challenge_ns >= self.challenge_every_ns:
            self._challenge_ns = now
            self.hw.write_challenge()

    def record(self, c: CycleTimes) -> None:
        if self.sync_due:
            self.sync_due = False
            self._fill_sample((c.wake - c.deadline) * 1e-3, self.rejected)
            self.log.append(self.sample)
            self.rejected = 0

    def after(self, now: int) -> None:
        self._integrate_substep()

    def skipped(self, periods: int) -> None:
        for _ in range(periods):
            self._integrate_substep()

    def _integrate_substep(self) -> None:
        tau1, tau2 = self.hw.torques()
        self.plant.substep(tau1, tau2, self.sub_dt)
        self.sub_index += 1
        if self.sub_index % self.substeps == 0:
            try:
                self.plant.finish_period()
            except FloatingPointError as exc:
                self._diverged(exc)

    def _diverged(self, exc: FloatingPointError) -> None:
        self.fault = True
        self.stop_reason = str(exc)
        self.runner.stop()

    def finished(self) -> bool:
        if 0 <= self.steps_wanted <= self.plant.steps:
            self.stop_reason = self.stop_reason or "duration reached"
            return True
        if self.log.error:
            self.stop_reason = f"log: {self.log.error}"
            return True
        return False

    # ------------------------------------------------------------------ lockstep
    def begin(self) -> None:
        pass

    def poll(self, timeout: float) -> bool:
        """A period is due at each SYNC."""
        due = self.hw.read_one(timeout) == SYNC
        self._challenge(self.clock())
        return due

    def lockstep_update(self, now: int) -> None:
        hw = self.hw
        self._inject()
        run = hw.both_latched()
        self._sync()
        if not self.started and hw.drives[0].enabled and hw.drives[1].enabled:
            self.started = True  # step 0: the first SYNC with both drives enabled
        self.advanced = run and self.started
        if self.advanced:
            self._fill_sample(0.0, 0)
            tau1, tau2 = hw.torques()
            try:
                self.plant.advance(tau1, tau2)
            except FloatingPointError as exc:
                self._diverged(exc)

    def lockstep_write(self, now: int) -> None:
        self._send_tpdos()

    def lockstep_record(self) -> None:
        if self.advanced:
            self.log.append(self.sample)

    # ------------------------------------------------------------------ life
    def stop(self, *_: object) -> None:
        self.stop_reason = self.stop_reason or "stopped by signal"
        self.runner.stop()

    def run(self) -> None:
        with realtime_privileges(self.cfg.realtime) as self.realtime_report:
            self.cpu.start()
            self.hw.boot()
            try:
                if self.cfg.lockstep:
                    self.runner.run_lockstep(LockstepDrives(self), 0.01)
                else:
                    self.runner.run_realtime(self)
            finally:
                self.hw.shutdown()

    # ------------------------------------------------------------------ results
    def summary(self) -> dict[str, Any]:
        p, hw = self.cfg.plant, self.hw
        return {
            "role": "plant",
            "profile": "cia402",
            "mode": "lockstep" if self.cfg.lockstep else "realtime",
            "model": p.model,
            "steps": self.plant.steps,
            "sim_time_s": self.plant.t,
            "stop_reason": self.stop_reason,
            "encoder_to_torque_latency_us": percentiles(self.latency.column("latency_us")),
            "wake_lateness_us": percentiles(self.log.column("lateness_us")),
            **hw.frames_summary(),
            "torque_frames_accepted": hw.rpdo_accepted,
            "torque_frames_lost": self.unanswered_syncs,
            "merged_syncs": self.merged_syncs,
            "rejected": hw.rejected_summary(),
            "watchdog_trips": sum(1 for d in hw.drives if d.fault_code == 0x8250),
            "missed_substeps": self.runner.missed,
            "faults_active": self.cfg.faults.active_names(p.encoder_noise_counts,
                                                          p.torque_limit > 0,
                                                          self.current_active)
            + [n for n, on in (("drive_fault", self.options.drive_fault_at_s >= 0),
                               ("heartbeat_stop", self.options.heartbeat_stop_at_s >= 0)) if on],
            "faults_injected": dict(hw.injector.counts)
            | {"drive_fault": int(self.fault_injected),
               "heartbeat_stop": int(self.heartbeat_stopped)},
            "estopped": hw.estopped,
            "realtime": self.realtime_report,
            "cpu_percent_of_one_core": round(self.cpu.percent(), 1),
            "log_rows_dropped": self.log.dropped + self.latency.dropped,
            "log_error": self.log.error,
            "config": to_dict(self.cfg) | {"cia402": to_dict(self.options)},
        }

    def save(self, run_dir: str | Path) -> None:
        d = Path(run_dir)
        d.mkdir(parents=True, exist_ok=True)
        self.log.save_csv(d / "plant_trace.csv")
        write_json_atomic(d / "plant_summary.json", self.summary())


class LockstepDrives:
    """The drives' lockstep face for the runner: SYNC -> apply, advance -> TPDOs."""

    def __init__(self, node: Cia402PlantNode) -> None:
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
