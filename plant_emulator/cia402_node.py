"""The plant emulator as two CiA 402 drives: the same arm, integrator and logs as
``node.PlantNode``, behind the CANopen hardware interface.

Real time: the runner ticks at ``substeps`` times the rate and integrates one RK4 substep per
tick with the torques the drives apply.  A SYNC (read within one substep of its arrival) makes
every drive apply the RPDO latched since the previous SYNC and sample: the TPDOs carry the
state at that instant.  A drive in OPERATION_ENABLED that gets no RPDO for ``watchdog_ms``
faults (EMCY 0x8250) and zeroes its torque.

A stall of the emulator itself (the host stopped it, a SIGSTOP) follows the DBC profile's
policy (``PlantNodeBase``): ``lag_freeze_ms`` (2) or more is not simulated (the arm would move
open-loop while nobody sees it) but counted in ``realtime_kept``; a shorter miss is caught up
with the torque held.  It is dealt with at the wake, before the bus is read: the drives'
watchdog does not count it as the master's silence, and the TPDOs of that cycle report the
state at that instant (reported first and integrated after, a 10 ms miss reached the master
as 10 ms of motion in one SYNC: a velocity spike, the torque kicked, TRACKING_LIMIT) and
carry the flag.  How
the master learns it: (1) the drives answer only SYNCs, so a stalled emulator is silence to
it — FEEDBACK_STALE after ``feedback_timeout_periods`` (3 by default, over the 2 ms of
``lag_freeze_ms``: at the defaults every frozen stall faults the controller, and the
launcher's cause line names it from ``realtime_kept``); (2) with loosened limits, the first
TPDO1 after the stall carries statusword bit 14 (manufacturer-specific,
``cia402.SW_EMULATOR_LAGGING``), which the master honours only from drives whose EDS names
the emulator: that feedback set counts as one period (the arm moved one, not one per SYNC
sent) and as a lagging frame (PLANT_LAGGING above ``plant_lag_limit_per_s``), as the DBC
profile's lagging flag.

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from plant_emulator.cia402_hardware import SYNC, Cia402PlantHardware
from plant_emulator.node_base import LockstepFace, PlantNodeBase
from plant_emulator.node_config import PlantNodeConfig
from plant_emulator.plant import Plant
from uwarm_common import cia402
from uwarm_common.cia402_pdo import EDS_PATH, PDO_DBC_PATH
from uwarm_common.codec import Codec
from uwarm_common.config import to_dict
from uwarm_common.plain_codec import load_plain_codec
from uwarm_common.runner import CycleTimes
from uwarm_common.secoc import operator_key
from uwarm_common.timing import now_ns, sleep_until


@dataclass(frozen=True)
class Cia402Options:
    eds: str = str(EDS_PATH)
    pdo_dbc: str = str(PDO_DBC_PATH)
    drive_fault_at_s: float = -1.0  # inject: joint 2 faults (EMCY 0x5000) at this sim time
    heartbeat_stop_at_s: float = -1.0  # inject: joint 2's heartbeat stops at this sim time


class Cia402PlantNode(PlantNodeBase):
    def __init__(self, cfg: PlantNodeConfig, bus: can.BusABC, options: Cia402Options,
                 codec: Codec | None = None, clock: Callable[[], int] = now_ns,
                 sleep: Callable[[int, int], None] = sleep_until,
                 run_dir: str | Path | None = None) -> None:
        self.options = options
        self.bus = bus
        self.hw = Cia402PlantHardware(bus, load_plain_codec(options.pdo_dbc), options.eds,
                                      codec, operator_key(cfg.key_file, "plant"),
                                      cfg.faults.bus, cfg.lockstep, clock)
        self.plant = Plant(cfg.plant, self.hw.counts_per_rev)
        super().__init__(cfg, clock, sleep, run_dir, spin_every=1)
        self.counts_per_rad = self.hw.counts_per_rev / (2.0 * math.pi)
        self.watchdog_ns = round(cfg.watchdog_ms * 1e6)
        self.challenge_every_ns = cfg.status_period_ms * 1_000_000
        self._challenge_ns = 0
        self.sync_due = False
        self.merged_syncs = 0  # SYNCs that arrived within one substep of another
        self.advanced = False
        self.started = False  # lockstep: time starts when both drives are first enabled
        self.tpdo_sent_ns = 0
        self.unanswered_syncs = 0  # enabled drives with no RPDO before a SYNC
        self.fault_injected = False
        self.heartbeat_stopped = False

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
        self.hw.write_tpdos(self.plant.encoder_counts(), (x[2] * cpr, x[3] * cpr),
                            self.lag.take_pending())
        self.tpdo_sent_ns = self.clock()

    def torques(self) -> Sequence[float]:
        return self.hw.torques()

    def drives_enabled(self) -> bool:
        return self.hw.drives[0].enabled and self.hw.drives[1].enabled

    def watchdog_tripped(self) -> bool:
        return any(d.fault_code == 0x8250 for d in self.hw.drives)

    # ------------------------------------------------------------------ real time
    def read(self, now: int) -> None:
        late = self._own_stall(now)  # caught up or frozen before this cycle's TPDOs
        if late:
            self.hw.stalled(now - late, now)  # before the watchdog looks at it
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

    def skipped(self, periods: int) -> None:
        """Substeps whose deadlines passed: ``PlantNodeBase._catch_up``, the DBC profile's
        policy (a short miss integrated with the torque held, ``lag_freeze_ms`` or more not
        simulated but counted in ``realtime_kept``)."""
        self._catch_up_rest(periods)  # less what the wake dealt with (``read``)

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
            self._advance()

    def lockstep_write(self, now: int) -> None:
        self._send_tpdos()

    def lockstep_record(self) -> None:
        if self.advanced:
            self.log.append(self.sample)

    # ------------------------------------------------------------------ life
    def _run_loop(self) -> None:
        self.hw.boot()
        try:
            if self.cfg.lockstep:
                self.runner.run_lockstep(LockstepFace(self), 0.01)
            else:
                self.lag.origin_ns = self.clock()
                self.runner.run_realtime(self)
        finally:
            self.hw.shutdown()

    # ------------------------------------------------------------------ results
    def summary(self) -> dict[str, Any]:
        hw = self.hw
        return self._summary({"profile": "cia402"}, {
            **hw.frames_summary(),
            "torque_frames_accepted": hw.rpdo_accepted,
            "torque_frames_lost": self.unanswered_syncs,
            "merged_syncs": self.merged_syncs,
            "rejected": hw.rejected_summary(),
            "watchdog_trips": sum(1 for d in hw.drives if d.fault_code == 0x8250),
            "missed_substeps": self.runner.missed,
            "skipped_periods": self.skipped_periods,
            "realtime_kept": self.realtime_kept(),
            "faults_active": self.active_fault_names()
            + [n for n, on in (("drive_fault", self.options.drive_fault_at_s >= 0),
                               ("heartbeat_stop", self.options.heartbeat_stop_at_s >= 0)) if on],
            "faults_injected": dict(hw.injector.counts)
            | {"drive_fault": int(self.fault_injected),
               "heartbeat_stop": int(self.heartbeat_stopped)},
            "estopped": hw.estopped,
        }, to_dict(self.cfg) | {"cia402": to_dict(self.options)})
