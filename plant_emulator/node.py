"""The plant-emulator process, wired: hardware interface + drive guard + plant + runner.

Real time: the runner ticks at ``substeps`` times the frame rate.  Each substep drains the
bus (a torque is applied within one substep of its arrival, as a drive would), checks the
watchdog and integrates one RK4 substep with the held torque; the first substep of each
period also sends the encoder frame of the state at that instant.  Deadlines the plant
missed are still integrated, so simulated time stays locked to wall time.

Lockstep: send the encoder frame for step k, wait for the torque frame that echoes its
counter, integrate one period with it, repeat.  Until a valid torque frame has arrived the
watchdog bit is set and frames are re-sent every ``handshake_ms``, so start order does not
matter and the controller never steps on a frame the plant did not advance.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from plant_emulator.guard import DriveGuard
from plant_emulator.hardware import LOST_ON_BUS, PlantHardware
from plant_emulator.node_base import NAN, LockstepFace, PlantNodeBase
from plant_emulator.node_config import PlantNodeConfig
from plant_emulator.plant import Plant
from uwarm_common.codec import Codec
from uwarm_common.config import to_dict
from uwarm_common.frames import JointFeedback, OperatorEvent, PlantStatus, TorqueCommand
from uwarm_common.protocol import OpCommand, check_protocol
from uwarm_common.runlog import FrameBytes, fill_frame_bytes
from uwarm_common.runner import CycleTimes
from uwarm_common.secoc import operator_key
from uwarm_common.secured import check_profile_choice
from uwarm_common.timing import now_ns, sleep_until


@dataclass(slots=True)
class AcceptedTorqueFrame(FrameBytes):
    """One row of plant_torque_rx.csv per accepted torque frame: its bytes, and whether it
    took effect (1) or arrived while zero torque was latched (0: e-stop, BUS_CONFLICT, a
    changed epoch, a tripped watchdog awaiting RESET and a fresh ENABLE)."""

    applied: float = NAN


class PlantNode(PlantNodeBase):
    def __init__(self, cfg: PlantNodeConfig, bus: can.BusABC, codec: Codec,
                 clock: Callable[[], int] = now_ns,
                 sleep: Callable[[int, int], None] = sleep_until,
                 run_dir: str | Path | None = None, frame_key: bytes | None = None) -> None:
        """``frame_key``: the secured CAN FD profile's key (its DBC's cyclic frames are FD)."""
        check_protocol(codec)
        check_profile_choice(codec, frame_key is not None)
        self.bus = bus
        self.hw = PlantHardware(bus, codec, cfg.counter_max_delta, cfg.faults.bus, cfg.lockstep,
                                clock, key=operator_key(cfg.key_file, "plant"),
                                frame_key=frame_key)
        self.plant = Plant(cfg.plant, self.hw.counts_per_rev)
        super().__init__(cfg, clock, sleep, run_dir, spin_every=cfg.plant.substeps)
        self.guard = DriveGuard(round(cfg.watchdog_ms * 1e6), self.hw.torque_frames.range)
        p = cfg.plant
        self.status_every = max(1, round(cfg.status_period_ms * 1e-3 * p.rate_hz))
        self.faults_active = cfg.faults.active_bits(p.encoder_noise_counts, p.torque_limit > 0,
                                                    self.current_active)
        # every torque frame accepted, byte-exact (the controller logs those it sent)
        self.torque_rx = self._file_log("plant_torque_rx", AcceptedTorqueFrame)
        self.rx_row = AcceptedTorqueFrame()
        self.feedback = JointFeedback()
        self.feedback.lockstep = cfg.lockstep
        self.status = PlantStatus()
        self.status.lockstep = cfg.lockstep
        self.last_echo = -1
        self.tick = False  # this substep is the first of a period (feedback goes out)
        self.lateness_us = 0.0
        self.skipped_exchanges = 0  # lockstep periods advanced on held torque (injected loss)
        self.delivered = True
        self._waiting_for = -1
        self._waiting_tripped = False  # the frame we wait on went out while tripped
        self._sent_ns = 0
        self._step_due = False
        self.conflicts = 0

    # ------------------------------------------------------------------ frames in
    def on_torque(self, cmd: TorqueCommand, now: int) -> None:
        first = self.guard.command(cmd.tau1, cmd.tau2, cmd.enable, now)
        guard = self.guard  # latched (e-stop, BUS_CONFLICT, a tripped watchdog): not applied
        self.rx_row.applied = 0.0 if guard.estopped or guard.latched else 1.0
        self.torque_rx.append(fill_frame_bytes(self.rx_row, self.hw.torque_data))
        echo = cmd.echo_counter
        if first or echo == self.last_echo:
            return  # first reply after start or a trip, or a re-sent hold: not a latency
        self.last_echo = echo
        sent = self.hw.sent_ns[echo]
        self.last_latency_us = (cmd.arrival_ns - sent) * 1e-3 if sent else math.nan
        self.latency_row.latency_us = self.last_latency_us
        self.latency.append(self.latency_row)

    def on_operator(self, event: OperatorEvent) -> None:
        if event.command == OpCommand.ESTOP:  # defence in depth: the drives obey too
            self.guard.estop()
        elif event.command == OpCommand.RESET:
            self.guard.reset()  # a latched watchdog trip then waits for a fresh ENABLE
            self.hw.clear_latches()  # BUS_CONFLICT, and a changed epoch (re-sync afresh)

    def _check_conflict(self) -> None:
        """A second talker was seen (or the torque stream's epoch changed within the run):
        zero torque, latched like an e-stop, reported in the feedback's fault bit, until a
        RESET."""
        if self.hw.conflict and not self.guard.estopped:
            self.guard.estop()
            self.conflicts += 1

    def send_feedback(self) -> int:
        fb = self.feedback
        fb.lagging = self.lag.take_pending()
        fb.counts1, fb.counts2 = self.plant.encoder_counts()
        fb.watchdog_tripped = self.guard.tripped
        fb.plant_fault = self.fault or self.hw.conflict
        self.delivered = self.hw.write_feedback(fb)
        return fb.counter

    def send_status(self) -> None:
        st = self.status
        st.watchdog_tripped = self.guard.tripped
        st.lagging = self.lag.take_status()
        st.watchdog_latched = self.guard.latched
        st.estopped = self.guard.estopped
        st.faults_active = self.faults_active
        st.sim_time = self.plant.t % 16777.0
        st.rejected = self.hw.rejected_total()
        self.hw.write_status(st)

    def torques(self) -> Sequence[float]:
        return self.guard.tau

    def drives_enabled(self) -> bool:
        return self.guard.enable

    def watchdog_tripped(self) -> bool:
        return self.guard.tripped

    # ------------------------------------------------------------------ real time
    def read(self, now: int) -> None:
        self.tick = self.runner.times.index % self.substeps == 0
        self.hw.release_delayed(now)
        self.rejected += self.hw.read(now, self.on_torque, self.on_operator)
        if self.hw.conflict:
            self._check_conflict()

    def update(self, now: int) -> None:
        self.guard.check(now)

    def write(self, now: int) -> None:
        if self.tick:
            self.send_feedback()
            if self.plant.steps % self.status_every == 0:
                self.send_status()

    def record(self, c: CycleTimes) -> None:
        if self.tick:
            self._fill_sample((c.wake - c.deadline) * 1e-3, self.rejected)
            self.log.append(self.sample)
            self.rejected = 0

    def skipped(self, periods: int) -> None:
        """Substeps whose deadlines passed (``PlantNodeBase._catch_up``: a short miss is
        integrated, ``lag_freeze_ms`` or more is not simulated but counted and flagged); the
        watchdog does not count a whole missed period or more (our stall, not its silence)."""
        if periods >= self.substeps:
            self.guard.stalled(periods * self.runner.period_ns)
        self._catch_up(periods)

    # ------------------------------------------------------------------ lockstep
    def begin(self) -> None:
        self.hw.write_challenge()  # the epoch first: the controller syncs before frame 0
        self._next_feedback()

    def poll(self, timeout: float) -> bool:
        """A period is due when the torque answering our last feedback arrived, or when an
        exchange was lost (the drive then holds its last torque: zero-order hold)."""
        if not self.delivered and not self.guard.tripped:
            self.skipped_exchanges += 1  # our frame was lost: no reply can come
            return True
        was_tripped = self.guard.tripped
        echo, operator = self.hw.read_one(timeout)
        now = self.clock()
        if operator:
            self.on_operator(self.hw.operator)
        if self.hw.conflict:
            self._check_conflict()
        if echo >= 0:
            self.on_torque(self.hw.torque, now)
        if echo == LOST_ON_BUS and not was_tripped:
            self.skipped_exchanges += 1  # the reply was lost on the bus
            return True
        handshake = self.guard.tripped or self._waiting_tripped
        if echo < 0 or echo != self._waiting_for:
            limit = self.cfg.handshake_ms if handshake else self.cfg.lockstep_resend_ms
            if now - self._sent_ns > limit * 1e6:
                self._next_feedback()  # same state, new counter
            return False
        if was_tripped or self._waiting_tripped:
            # the handshake reply: step 0 starts with a live frame.  Not only "tripped until
            # now": the reply to an older re-sent handshake frame untrips the guard too, and
            # stepping on the answer to a handshake frame made the run depend on stalls
            self._next_feedback()
            return False
        return True

    def _next_feedback(self) -> None:
        # the controller steps only on our frames: if it lost our epoch (a restart, a storm)
        # it must get it back at once
        self.hw.write_challenge()
        self._waiting_tripped = self.guard.tripped  # a handshake frame: its reply is too
        self._waiting_for = self.send_feedback()
        self._sent_ns = self.clock()

    def lockstep_update(self, now: int) -> None:
        self._fill_sample(0.0, 0)
        self._advance()
        if self.plant.steps % self.status_every == 0:
            self.send_status()

    def lockstep_write(self, now: int) -> None:
        self._next_feedback()

    def lockstep_record(self) -> None:
        self.log.append(self.sample)

    # ------------------------------------------------------------------ life
    def _run_loop(self) -> None:
        if self.cfg.lockstep:
            self.runner.run_lockstep(LockstepFace(self), 0.01)
        else:
            self.hw.discard_backlog()
            self.send_status()  # the epoch before the first feedback frame
            self.lag.origin_ns = self.clock()
            self.runner.run_realtime(self)

    # ------------------------------------------------------------------ results
    def summary(self) -> dict[str, Any]:
        return self._summary({}, {
            **self.hw.frames_summary(),
            "rejected": self.hw.rejected_summary(),
            "watchdog_trips": self.guard.trips,
            "watchdog_latched": self.guard.latched,  # at the end: RESET + ENABLE never came
            "watchdog_latched_s": self.guard.latched_time_ns(self.clock()) * 1e-9,
            "epoch_changes": self.hw.epoch_changes,
            "missed_substeps": self.runner.missed,
            "skipped_periods": self.skipped_periods,
            "realtime_kept": self.realtime_kept(),
            "skipped_exchanges": self.skipped_exchanges,
            "faults_active": self.active_fault_names(),
            "faults_injected": dict(self.hw.injector.counts),
            "estopped": self.guard.estopped,
            "bus_conflicts_latched": self.conflicts,
        }, to_dict(self.cfg))
