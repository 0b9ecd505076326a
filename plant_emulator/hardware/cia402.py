"""The plant's I/O for the CiA 402 profile: two emulated drives (``cia402_link`` for the
cyclic frames, ``cia402_bringup`` for NMT, SDO, heartbeat, EMCY).

Real time: a SYNC (read within one substep of its arrival) makes every drive apply the RPDO
latched since the previous SYNC and sample: the TPDOs carry the state at that instant.  A
drive in OPERATION_ENABLED that gets no RPDO for ``watchdog_ms`` faults (EMCY 0x8250) and
zeroes its torque.

A stall of the emulator itself (the host stopped it, a SIGSTOP) follows the DBC profile's
policy (``stepping.ArmClock``): ``lag_freeze_ms`` (2) or more is not simulated (the arm would
move open-loop while nobody sees it) but counted in ``realtime_kept``; a shorter miss is
caught up with the torque held.  It is dealt with at the wake, before the bus is read
(``stall_at_wake``): the drives' watchdog does not count it as the master's silence, and the
TPDOs of that cycle report the state at that instant (reported first and integrated after,
a 10 ms miss reached the master as 10 ms of motion in one SYNC: a velocity spike, the torque
kicked, TRACKING_LIMIT) and carry the flag.  How the master learns it: (1) the drives answer
only SYNCs, so a stalled emulator is silence to it — FEEDBACK_STALE after
``feedback_timeout_periods`` (3 by default, over the 2 ms of ``lag_freeze_ms``: at the
defaults every frozen stall faults the controller, and the launcher's cause line names it
from ``realtime_kept``); (2) with loosened limits, the first TPDO1 after the stall carries
statusword bit 14 (manufacturer-specific, ``cia402.SW_EMULATOR_LAGGING``), which the master
honours only from drives whose EDS names the emulator: that feedback set counts as one
period (the arm moved one, not one per SYNC sent) and as a lagging frame (PLANT_LAGGING above
``plant_lag_limit_per_s``), as the DBC profile's lagging flag.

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
from typing import Any

import can

from plant_emulator.drives.cia402 import EMCY_COMMAND_WATCHDOG
from plant_emulator.hardware.cia402_link import SYNC, Cia402PlantHardware
from plant_emulator.logs import PlantLogs
from plant_emulator.node_config import PlantNodeConfig
from plant_emulator.stepping import ArmClock
from uwarm_common import cia402
from uwarm_common.cia402_pdo import EDS_PATH, PDO_DBC_PATH
from uwarm_common.codec import Codec
from uwarm_common.config import to_dict
from uwarm_common.plain_codec import load_plain_codec
from uwarm_common.secoc import operator_key


@dataclass(frozen=True)
class Cia402Options:
    eds: str = str(EDS_PATH)
    pdo_dbc: str = str(PDO_DBC_PATH)
    drive_fault_at_s: float = -1.0  # inject: joint 2 faults (EMCY 0x5000) at this sim time
    heartbeat_stop_at_s: float = -1.0  # inject: joint 2's heartbeat stops at this sim time


class Cia402PlantIO:
    stall_at_wake = True
    spin_every_substep = True

    def __init__(self, cfg: PlantNodeConfig, bus: can.BusABC, options: Cia402Options,
                 codec: Codec | None, clock: Callable[[], int]) -> None:
        self.options, self.clock = options, clock
        self.hw = Cia402PlantHardware(bus, load_plain_codec(options.pdo_dbc), options.eds,
                                      codec, operator_key(cfg.key_file, "plant"),
                                      cfg.faults.bus, cfg.lockstep, clock)
        self.counts_per_rev = self.hw.counts_per_rev
        self.counts_per_rad = self.hw.counts_per_rev / (2.0 * math.pi)
        self.watchdog_ns = round(cfg.watchdog_ms * 1e6)
        self.challenge_every_ns = cfg.status_period_ms * 1_000_000
        self._challenge_ns = 0
        self.sync_due = False
        self.merged_syncs = 0  # SYNCs that arrived within one substep of another
        self.started = False  # lockstep: time starts when both drives are first enabled
        self.tpdo_sent_ns = 0
        self.unanswered_syncs = 0  # enabled drives with no RPDO before a SYNC
        self.fault_injected = False
        self.heartbeat_stopped = False

    def attach(self, arm: ArmClock, logs: PlantLogs) -> None:
        self.arm, self.plant, self.logs = arm, arm.plant, logs

    # ------------------------------------------------------------------ the drives
    def _on_sync(self, counter: int) -> None:
        if self.sync_due:
            self.merged_syncs += 1
        self.sync_due = True

    def _sync(self) -> None:
        """SYNC: every drive applies what was latched since the previous one (and the TPDO
        -> RPDO latency of this exchange is noted)."""
        hw = self.hw
        if self._both_latched() and self.tpdo_sent_ns:
            self.logs.latency_us((max(hw.rpdo_ns) - self.tpdo_sent_ns) * 1e-3)
        elif hw.drives[0].enabled or hw.drives[1].enabled:
            self.unanswered_syncs += 1
        for j, drive in enumerate(hw.drives):
            drive.on_sync(hw.latched[j], hw.controlword[j], hw.target[j])
            hw.latched[j] = False

    def _inject(self) -> None:
        t, o = self.plant.t, self.options
        if 0 <= o.drive_fault_at_s <= t and not self.fault_injected:
            self.fault_injected = True
            self.hw.bringup.fault(1, cia402.EMCY_DRIVE_FAULT)
        if 0 <= o.heartbeat_stop_at_s <= t and not self.heartbeat_stopped:
            self.heartbeat_stopped = True
            self.hw.bringup.stop_heartbeat(1)

    def _send_tpdos(self) -> None:
        x, cpr = self.plant.x, self.counts_per_rad
        self.hw.tpdos.write(self.hw.syncs, self.plant.encoder_counts(),
                            (x[2] * cpr, x[3] * cpr), self.arm.lag.take_pending())
        self.tpdo_sent_ns = self.clock()

    def _challenge(self, now: int) -> None:
        """PLANT_CHALLENGE every status period (the operator's RESET answers its nonce)."""
        if now - self._challenge_ns >= self.challenge_every_ns:
            self._challenge_ns = now
            self.hw.write_challenge()

    def torques(self) -> Sequence[float]:
        d = self.hw.drives
        return d[0].torque_nm(), d[1].torque_nm()

    def _both_latched(self) -> bool:
        latched = self.hw.latched  # an RPDO to each drive since the last SYNC
        return latched[0] and latched[1]

    def drives_enabled(self) -> bool:
        return self.hw.drives[0].enabled and self.hw.drives[1].enabled

    def watchdog_tripped(self) -> bool:
        return any(d.fault_code == EMCY_COMMAND_WATCHDOG for d in self.hw.drives)

    # ------------------------------------------------------------------ real time
    def start(self, lockstep: bool) -> None:
        self.hw.bringup.boot()

    def stop(self) -> None:
        self.hw.bringup.shutdown()

    def read(self, now: int, first_substep: bool, stalled_ns: int) -> int:
        hw = self.hw
        if stalled_ns:
            for drive in hw.drives:  # before the watchdog looks at it: not the master's
                drive.stalled(now - stalled_ns, now)
        hw.tpdos.release_delayed(now)
        return hw.read(self._on_sync)

    def update(self, now: int) -> None:
        self._inject()
        if self.sync_due:
            self._sync()
        for j, drive in enumerate(self.hw.drives):  # in OPERATION_ENABLED, no RPDO for
            if drive.watchdog_expired(now, self.watchdog_ns):  # watchdog_ns in time we ran
                self.hw.bringup.fault(j, EMCY_COMMAND_WATCHDOG)  # the master is gone

    def write(self, now: int) -> bool:
        due = self.sync_due
        if due:
            self._send_tpdos()
            self.sync_due = False
        self._challenge(now)
        return due

    def skipped(self, substeps: int, substep_ns: int) -> None:
        pass  # the drives' watchdog discounts our stalls at the wake (``read``)

    # ------------------------------------------------------------------ lockstep
    def begin(self) -> None:
        pass

    def poll(self, timeout: float) -> bool:
        """A period is due at each SYNC."""
        due = self.hw.read_one(timeout) == SYNC
        self._challenge(self.clock())
        return due

    def step_due(self) -> bool:
        hw = self.hw
        self._inject()
        run = self._both_latched()
        self._sync()
        if not self.started and hw.drives[0].enabled and hw.drives[1].enabled:
            self.started = True  # step 0: the first SYNC with both drives enabled
        return run and self.started

    def reply(self) -> None:
        self._send_tpdos()

    # ------------------------------------------------------------------ results
    def summary(self, common: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any],
                                                       dict[str, Any]]:
        hw, o = self.hw, self.options
        return {"profile": "cia402"}, {
            **hw.frames_summary(),
            "torque_frames_accepted": hw.rpdo_accepted,
            "torque_frames_lost": self.unanswered_syncs,
            "merged_syncs": self.merged_syncs,
            "rejected": hw.rejected_summary(),
            "watchdog_trips": sum(1 for d in hw.drives if d.fault_code == EMCY_COMMAND_WATCHDOG),
            **{k: common[k] for k in ("missed_substeps", "skipped_periods", "realtime_kept")},
            "faults_active": common["faults_active"]
            + [n for n, on in (("drive_fault", o.drive_fault_at_s >= 0),
                               ("heartbeat_stop", o.heartbeat_stop_at_s >= 0)) if on],
            "faults_injected": dict(hw.injector.counts)
            | {"drive_fault": int(self.fault_injected),
               "heartbeat_stop": int(self.heartbeat_stopped)},
            "estopped": hw.estopped,
        }, {"cia402": to_dict(o)}
