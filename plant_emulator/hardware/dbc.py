"""The plant's I/O for the DBC profile (classic, secured classic, secured CAN FD): the drive
guard over the frames of ``dbc_link``.

Real time: each substep drains the bus (``on_torque``, ``on_operator``), checks the watchdog;
the first substep of each period sends the encoder frame of the state at that instant (and
every ``status_period_ms`` the status frames).

Lockstep: send the encoder frame for step k, wait for the torque frame that echoes its
counter, integrate one period with it, repeat.  Until a valid torque frame has arrived the
watchdog bit is set and frames are re-sent every ``handshake_ms``, so start order does not
matter and the controller never steps on a frame the plant did not advance.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import can

from plant_emulator.drives.guard import DriveGuard
from plant_emulator.hardware.dbc_link import (
    LOST_ON_BUS,
    PlantHardware,
    frames_summary,
    rejected_summary,
)
from plant_emulator.logs import PlantLogs
from plant_emulator.node_config import PlantNodeConfig
from plant_emulator.stepping import ArmClock
from uwarm_common.codec import Codec, load_codec
from uwarm_common.protocol import OpCommand, check_protocol
from uwarm_common.runlog import FrameBytes, RecordLog, fill_frame_bytes
from uwarm_common.secoc import operator_key
from uwarm_common.secured import check_profile_choice
from uwarm_common.streams import JointFeedback, OperatorEvent, PlantStatus, TorqueCommand


@dataclass(slots=True)
class AcceptedTorqueFrame(FrameBytes):
    """One row of plant_torque_rx.csv per accepted torque frame: its bytes, and whether it
    took effect (1) or arrived while zero torque was latched (0: e-stop, BUS_CONFLICT, a
    changed epoch, a tripped watchdog awaiting RESET and a fresh ENABLE)."""

    applied: float = math.nan


class DbcPlantIO:
    stall_at_wake = False  # a stall is the runner's ``skipped``: the watchdog discounts it
    spin_every_substep = False

    def __init__(self, cfg: PlantNodeConfig, bus: can.BusABC, codec: Codec | None,
                 clock: Callable[[], int], frame_key: bytes | None) -> None:
        """``frame_key``: the secured CAN FD profile's key (its DBC's cyclic frames are FD)."""
        codec = codec or load_codec(cfg.dbc or None)
        check_protocol(codec)
        check_profile_choice(codec, frame_key is not None)
        self.cfg, self.clock = cfg, clock
        self.hw = PlantHardware(bus, codec, cfg.counter_max_delta, cfg.faults.bus, cfg.lockstep,
                                clock, key=operator_key(cfg.key_file, "plant"),
                                frame_key=frame_key)
        self.counts_per_rev = self.hw.counts_per_rev
        self.guard = DriveGuard(round(cfg.watchdog_ms * 1e6), self.hw.torque_frames.range)
        p = cfg.plant
        self.status_every = max(1, round(cfg.status_period_ms * 1e-3 * p.rate_hz))
        self.faults_active = cfg.faults.active_bits(p.encoder_noise_counts, p.torque_limit > 0,
                                                    p.current.active)
        self.rx_row = AcceptedTorqueFrame()
        self.feedback, self.status = JointFeedback(), PlantStatus()
        self.feedback.lockstep = self.status.lockstep = cfg.lockstep
        self.last_echo = -1
        self.tick = False  # this substep is the first of a period (feedback goes out)
        self.skipped_exchanges = 0  # lockstep periods advanced on held torque (injected loss)
        self.delivered = True
        self._waiting_for, self._sent_ns = -1, 0
        self._waiting_tripped = False  # the frame we wait on went out while tripped
        self.conflicts = 0

    def attach(self, arm: ArmClock, logs: PlantLogs) -> None:
        self.arm, self.plant, self.logs = arm, arm.plant, logs
        # every torque frame accepted, byte-exact (the controller logs those it sent)
        self.torque_rx: RecordLog = logs.file_log("plant_torque_rx", AcceptedTorqueFrame)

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
        self.logs.latency_us((cmd.arrival_ns - sent) * 1e-3 if sent else math.nan)

    def on_operator(self, event: OperatorEvent) -> None:
        if event.command == OpCommand.ESTOP:  # defence in depth: the drives obey too
            self.guard.estop()
        elif event.command == OpCommand.RESET:
            self.guard.reset()  # a latched watchdog trip then waits for a fresh ENABLE
            self.hw.clear_latches()  # BUS_CONFLICT, and a changed epoch (re-sync afresh)

    def _check_conflict(self) -> None:
        """A second talker was seen (or the torque stream's epoch changed within the run):
        zero torque, latched like an e-stop, in the feedback's fault bit, until a RESET."""
        if self.hw.conflict and not self.guard.estopped:
            self.guard.estop()
            self.conflicts += 1

    # ------------------------------------------------------------------ frames out
    def send_feedback(self) -> int:
        fb = self.feedback
        fb.lagging = self.arm.lag.take_pending()
        fb.counts1, fb.counts2 = self.plant.encoder_counts()
        fb.watchdog_tripped = self.guard.tripped
        fb.plant_fault = bool(self.arm.error) or self.hw.conflict
        self.delivered = self.hw.sender.write(fb)
        return fb.counter

    def send_status(self) -> None:
        st = self.status
        st.watchdog_tripped = self.guard.tripped
        st.lagging = self.arm.lag.take_status()
        st.watchdog_latched = self.guard.latched
        st.estopped = self.guard.estopped
        st.faults_active = self.faults_active
        st.sim_time = self.plant.t % 16777.0
        st.rejected = self.hw.rejected_total()
        self.hw.status.write_status(st, self.hw.conflict, self.hw.epoch_changed)

    def torques(self) -> Sequence[float]:
        return self.guard.tau

    def drives_enabled(self) -> bool:
        return self.guard.enable

    def watchdog_tripped(self) -> bool:
        return self.guard.tripped

    # ------------------------------------------------------------------ real time
    def start(self, lockstep: bool) -> None:
        if not lockstep:
            self.hw.discard_backlog()
            self.send_status()  # the epoch before the first feedback frame

    def stop(self) -> None:
        pass

    def read(self, now: int, first_substep: bool, stalled_ns: int) -> int:
        self.tick = first_substep
        self.hw.release_delayed(now)
        rejected = self.hw.read(now, self.on_torque, self.on_operator)
        if self.hw.conflict:
            self._check_conflict()
        return rejected

    def update(self, now: int) -> None:
        self.guard.check(now)

    def write(self, now: int) -> bool:
        if self.tick:
            self.send_feedback()
            if self.plant.steps % self.status_every == 0:
                self.send_status()
        return self.tick

    def skipped(self, substeps: int, substep_ns: int) -> None:
        """The watchdog does not count a whole missed period or more (our stall, not the
        controller's silence)."""
        if substeps >= self.cfg.plant.substeps:
            self.guard.stalled(substeps * substep_ns)

    # ------------------------------------------------------------------ lockstep
    def begin(self) -> None:
        self.hw.status.write_challenge()  # the epoch first: the controller syncs before frame 0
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
        self.hw.status.write_challenge()
        self._waiting_tripped = self.guard.tripped  # a handshake frame: its reply is too
        self._waiting_for = self.send_feedback()
        self._sent_ns = self.clock()

    def step_due(self) -> bool:
        return True  # every due period advances (a lost exchange on the held torque)

    def reply(self) -> None:
        if self.plant.steps % self.status_every == 0:
            self.send_status()  # the status of the period just stepped, then its feedback
        self._next_feedback()

    # ------------------------------------------------------------------ results
    def summary(self, common: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any],
                                                       dict[str, Any]]:
        hw, guard = self.hw, self.guard
        return {}, {
            **frames_summary(hw),
            "rejected": rejected_summary(hw),
            "watchdog_trips": guard.trips,
            "watchdog_latched": guard.latched,  # at the end: RESET + ENABLE never came
            "watchdog_latched_s": guard.latched_time_ns(self.clock()) * 1e-9,
            "epoch_changes": hw.epoch_changes,
            **{k: common[k] for k in ("missed_substeps", "skipped_periods", "realtime_kept")},
            "skipped_exchanges": self.skipped_exchanges,
            "faults_active": common["faults_active"],
            "faults_injected": dict(hw.injector.counts),
            "estopped": guard.estopped,
            "bus_conflicts_latched": self.conflicts,
        }, {}
