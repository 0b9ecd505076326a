"""The plant emulator's CAN node: the arm behind encoder and torque frames.

Real time: every period, drain torque frames (keep the newest valid one), check the
watchdog, send the encoder frame of the state at this tick, then integrate one period with
the held torque.  Lockstep: send the encoder frame for step k, wait for the torque frame
that echoes its counter, integrate one period with it, repeat; until a valid torque frame
has arrived the watchdog bit is set and frames are re-sent every ``handshake_ms``, so start
order does not matter and the controller never steps on a frame the plant did not advance.

The plant matches each torque frame's echoed counter to the time it sent that encoder frame:
that is the encoder -> torque latency, measured on one clock (CLOCK_MONOTONIC).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from plant_emulator.faults import BusFaultInjector, FaultConfig
from plant_emulator.plant import Plant, PlantConfig
from uwarm_common.codec import Codec, Receiver, Status, Transmitter
from uwarm_common.config import require, to_dict
from uwarm_common.protocol import OPERATOR_RESYNC_NS, OpCommand, check_protocol
from uwarm_common.timing import (
    CpuMeter,
    CycleLog,
    RealtimeConfig,
    now_ns,
    percentiles,
    realtime_privileges,
    sleep_until,
    write_json_atomic,
)

PLANT_COLUMNS = ("t", "step", "q1", "q2", "qd1", "qd2", "tau1", "tau2", "enable",
                 "watchdog", "latency_us", "lateness_us", "rejected")


@dataclass(frozen=True)
class PlantNodeConfig:
    plant: PlantConfig = field(default_factory=PlantConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    lockstep: bool = False
    watchdog_ms: float = 20.0  # no valid torque for this long -> zero torque
    handshake_ms: float = 20.0  # lockstep: re-send feedback this often until the first reply
    lockstep_resend_ms: float = 1000.0  # lockstep: re-send if a reply is this late
    duration_s: float = 0.0  # 0 = until stopped
    status_period_ms: int = 10
    counter_max_delta: int = 3
    realtime: RealtimeConfig = field(default_factory=lambda: RealtimeConfig(priority=70,
                                                                           spin_us=50))
    dbc: str = ""

    def __post_init__(self) -> None:
        require(self.watchdog_ms > 0, "watchdog_ms must be > 0")
        require(self.handshake_ms > 0, "handshake_ms must be > 0")
        require(self.duration_s >= 0, "duration_s must be >= 0")
        require(self.status_period_ms >= 1, "status_period_ms must be >= 1")


class PlantNode:
    def __init__(self, cfg: PlantNodeConfig, bus: can.BusABC, codec: Codec,
                 capacity: int | None = None, clock: Callable[[], int] = now_ns,
                 run_dir: str | Path | None = None) -> None:
        check_protocol(codec)
        self.cfg = cfg
        self.bus = bus
        self.codec = codec
        self.clock = clock
        cpr = codec.encoder_counts_per_rev("ENCODER_FEEDBACK", "Encoder_Joint1")
        self.plant = Plant(cfg.plant, cpr)
        self.period_ns = round(1e9 * cfg.plant.period)
        tq = codec["TORQUE_COMMAND"]
        self.rx_torque = Receiver(tq, cfg.counter_max_delta)
        self.rx_operator = Receiver(codec["OPERATOR_COMMAND"], 14, OPERATOR_RESYNC_NS)
        self.i_echo = tq.index("TorqueCmd_EchoCounter")
        self.i_j1, self.i_j2 = tq.index("TorqueCmd_Joint1"), tq.index("TorqueCmd_Joint2")
        self.i_en = tq.index("TorqueCmd_Enable")
        j1 = tq.signal("TorqueCmd_Joint1")
        self.tau_range = (j1.minimum, j1.maximum)
        self.i_op = codec["OPERATOR_COMMAND"].index("OpCmd_Command")
        self.torque_id = tq.frame_id
        self.operator_id = codec["OPERATOR_COMMAND"].frame_id
        self.ignored_ids = {codec[n].frame_id for n in (
            "ENCODER_FEEDBACK", "CONTROLLER_STATUS", "CONTROLLER_SURFACE",
            "CONTROLLER_TRACKING", "PLANT_STATUS")}
        self.tx_encoder = Transmitter(codec["ENCODER_FEEDBACK"])
        self.tx_status = Transmitter(codec["PLANT_STATUS"])
        enc = codec["ENCODER_FEEDBACK"]
        self.i_c1, self.i_c2 = enc.index("Encoder_Joint1"), enc.index("Encoder_Joint2")
        self.i_wd = enc.index("Encoder_WatchdogTripped")
        self.i_lockstep = enc.index("Encoder_Lockstep")
        self.i_fault = enc.index("Encoder_PlantFault")
        self.msg_encoder = can.Message(arbitration_id=enc.frame_id, is_extended_id=False,
                                       data=bytearray(enc.length))
        self._i_status = self.tx_status.codec.indices(
            "PlantStatus_WatchdogTripped", "PlantStatus_Lockstep", "PlantStatus_FaultsActive",
            "PlantStatus_SimTime", "PlantStatus_Rejected")
        self.msg_status = can.Message(arbitration_id=self.tx_status.codec.frame_id,
                                      is_extended_id=False, data=bytearray(8))
        self.sent_at = [0] * 16  # send time of each encoder counter value
        self.injector = BusFaultInjector(cfg.faults.bus)
        self.pending: list[tuple[int, can.Message, int]] = []  # delayed frames (release, msg, n)
        self.held: tuple[can.Message, int] | None = None  # frame held back for reordering
        self.faults_active = cfg.faults.active_bits(cfg.plant.encoder_noise_counts,
                                                    cfg.plant.torque_limit > 0)
        self.tau = [0.0, 0.0]
        self.enable = False
        self.last_valid_ns = 0
        self.watchdog_tripped = True  # until the first valid torque frame
        self.watchdog_trips = 0
        self.estopped = False
        self.fault = False
        self.last_latency_us = math.nan
        self.last_echo = -1
        self.unknown = 0
        self.not_data = 0
        self.send_errors = 0
        self.delivered = True
        self._waiting_for = -1
        self._sent_ns = 0
        self.skipped_exchanges = 0  # lockstep periods advanced on held torque (injected loss)
        self.skipped_periods = 0
        self._offset_ns = time.time_ns() - now_ns()  # CLOCK_REALTIME - CLOCK_MONOTONIC
        self.running = True
        self.cpu = CpuMeter()
        self.realtime_report: dict[str, str] = {}
        self.status_every = max(1, round(cfg.status_period_ms * 1e-3 * cfg.plant.rate_hz))
        if capacity is None:
            seconds = cfg.duration_s if cfg.duration_s > 0 else 600.0
            capacity = int(seconds * cfg.plant.rate_hz) + 1000
        d = Path(run_dir) if run_dir else None
        self.log = CycleLog(capacity, PLANT_COLUMNS,
                            backing=d / "plant_trace.partial.npy" if d else None)
        self.latency = CycleLog(capacity, ("latency_us",))

    def stop(self, *_: object) -> None:
        self.running = False

    # ------------------------------------------------------------------ frames
    def handle(self, msg: can.Message, now: int) -> int:
        """Returns the echoed counter of an accepted torque frame, -1 otherwise."""
        if msg.is_error_frame or msg.is_remote_frame or msg.is_fd or msg.is_extended_id:
            self.not_data += 1
            return -1
        fid = msg.arbitration_id
        if fid == self.torque_id:
            if self.injector.active and self.injector.drop_rx():
                return -2  # lost on the (emulated) bus: never reached the drive
            if self.rx_torque.accept(msg.data) != Status.OK:
                return -1
            v = self.rx_torque.values
            if not self.estopped:
                self.enable = v[self.i_en] >= 0.5
                lo, hi = self.tau_range  # a raw field can exceed the DBC range: clamp
                self.tau[0] = min(max(v[self.i_j1], lo), hi) if self.enable else 0.0
                self.tau[1] = min(max(v[self.i_j2], lo), hi) if self.enable else 0.0
            self.last_valid_ns = now
            echo = int(v[self.i_echo])
            if self.watchdog_tripped:  # first reply after start or a trip: not a latency
                self.watchdog_tripped = False
                return echo
            if echo == self.last_echo:
                return echo  # the controller re-sent its held torque: no new latency sample
            self.last_echo = echo
            sent = self.sent_at[echo]
            # arrival by the kernel's receive timestamp where there is one: the substep
            # polling delay is the plant's, not the controller's
            arrival = int(msg.timestamp * 1e9) - self._offset_ns if msg.timestamp else now
            self.last_latency_us = (arrival - sent) * 1e-3 if sent else math.nan
            r = self.latency.row()
            if r is not None:
                r[0] = self.last_latency_us
            return echo
        if fid == self.operator_id:
            if self.rx_operator.accept(msg.data, now) == Status.OK:
                command = int(self.rx_operator.values[self.i_op])
                if command == OpCommand.ESTOP:  # defence in depth: the drives obey too
                    self.estopped = True
                    self.tau[0] = self.tau[1] = 0.0
                elif command == OpCommand.RESET:
                    self.estopped = False
            return -1
        if fid not in self.ignored_ids:
            self.unknown += 1
        return -1

    def rejected_total(self) -> int:
        return (sum(self.rx_torque.rejected) + sum(self.rx_operator.rejected) + self.unknown
                + self.not_data)

    def _watchdog(self, now: int) -> None:
        if not self.watchdog_tripped and now - self.last_valid_ns > self.cfg.watchdog_ms * 1e6:
            self.watchdog_tripped = True
            self.watchdog_trips += 1
        if self.watchdog_tripped or self.estopped:
            self.tau[0] = self.tau[1] = 0.0

    def send_feedback(self) -> int:
        tx = self.tx_encoder
        c1, c2 = self.plant.encoder_counts()
        v = tx.values
        v[self.i_c1], v[self.i_c2] = c1, c2
        v[self.i_wd] = 1 if self.watchdog_tripped else 0
        v[self.i_lockstep] = 1 if self.cfg.lockstep else 0
        v[self.i_fault] = 1 if self.fault else 0
        counter = tx.counter
        self.msg_encoder.data[:] = tx.pack()
        self.sent_at[counter] = self.clock()
        self.delivered = self._emit(self.msg_encoder)
        return counter

    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except can.CanError:
            self.send_errors += 1

    def _emit(self, msg: can.Message) -> bool:
        """Send through the fault injector.  False: the frame will not arrive intact (in
        lockstep that skips the exchange instead of waiting for a reply that cannot come)."""
        if not self.injector.active:
            self._send(msg)
            return True
        data = bytearray(msg.data)
        corrupted_before = self.injector.counts["corrupted"]
        copies, delay, hold = self.injector.plan_tx(data)
        if copies == 0:
            return False
        frame = can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False)
        intact = self.injector.counts["corrupted"] == corrupted_before
        if not self.cfg.lockstep:
            if delay > 0.0:
                self.pending.append((self.clock() + int(delay * 1e9), frame, copies))
                return intact
            if hold and self.held is None:
                self.held = (frame, copies)
                return intact
        for _ in range(copies):
            self._send(frame)
        if self.held is not None:
            held, n = self.held
            self.held = None
            for _ in range(n):
                self._send(held)
        return intact

    def _release_delayed(self, now: int) -> None:
        if self.pending:
            due = [p for p in self.pending if p[0] <= now]
            if due:
                self.pending = [p for p in self.pending if p[0] > now]
                for _, frame, n in due:
                    for _ in range(n):
                        self._send(frame)

    def send_status(self) -> None:
        tx = self.tx_status
        v = tx.values
        i_wd, i_ls, i_faults, i_time, i_rej = self._i_status
        v[i_wd] = 1 if self.watchdog_tripped else 0
        v[i_ls] = 1 if self.cfg.lockstep else 0
        v[i_faults] = self.faults_active
        v[i_time] = self.plant.t % 16777.0
        v[i_rej] = self.rejected_total()
        self.msg_status.data[:] = tx.pack()
        self._send(self.msg_status)

    def _record(self, lateness_us: float, rejected: int) -> None:
        r = self.log.row()
        if r is None:
            return
        p, x = self.plant, self.plant.x
        r[0], r[1] = p.t, p.steps
        r[2], r[3], r[4], r[5] = x[0], x[1], x[2], x[3]
        r[6], r[7] = self.tau[0], self.tau[1]
        r[8] = 1 if self.enable else 0
        r[9] = 1 if self.watchdog_tripped else 0
        r[10] = self.last_latency_us
        r[11] = lateness_us
        r[12] = rejected

    def _substep(self, dt: float) -> None:
        self.plant.substep(self.tau[0], self.tau[1], dt)

    def _advance(self) -> None:
        try:
            self.plant.advance(self.tau[0], self.tau[1])
        except FloatingPointError:
            self.fault = True
            self.running = False
            raise

    # ------------------------------------------------------------------ loops
    def run(self) -> None:
        with realtime_privileges(self.cfg.realtime) as self.realtime_report:
            self.cpu.start()
            (self._run_lockstep if self.cfg.lockstep else self._run_realtime)()

    def _steps_wanted(self) -> int:
        d = self.cfg.duration_s
        return round(d * self.cfg.plant.rate_hz) if d > 0 else -1

    def _run_realtime(self) -> None:
        """Tick: send feedback of the state now.  Then integrate the period in substeps,
        draining the bus before each, so a torque is applied within one substep of its
        arrival (as a drive would), not a whole period later."""
        period = self.period_ns
        substeps = self.cfg.plant.substeps
        sub_ns = period // substeps
        sub_dt = self.cfg.plant.period / substeps
        spin = self.cfg.realtime.spin_us * 1000 if self.cfg.realtime.enabled else 0
        start = self.clock() + period
        k = 0
        wanted = self._steps_wanted()
        bus, clock = self.bus, self.clock
        while self.running and (wanted < 0 or self.plant.steps < wanted):
            tick = start + k * period
            rejected_before = self.rejected_total()
            lateness = 0.0
            for i in range(substeps):
                deadline = tick + i * sub_ns
                sleep_until(deadline, spin if i == 0 else 0)  # the tick sends feedback
                now = clock()
                if i == 0:
                    lateness = (now - deadline) * 1e-3
                self._release_delayed(now)
                msg = bus.recv(0.0)
                while msg is not None:
                    self.handle(msg, now)
                    msg = bus.recv(0.0)
                self._watchdog(now)
                if i == 0:
                    self.send_feedback()
                    if k % self.status_every == 0:
                        self.send_status()
                    self._record(lateness, self.rejected_total() - rejected_before)
                self._substep(sub_dt)
            self.plant.finish_period()
            k += 1
            behind = clock() - (start + k * period)
            if behind > period:  # keep sim time locked to wall time: skip, count
                skipped = behind // period
                self.skipped_periods += skipped
                for _ in range(skipped):
                    self._advance()
                k += skipped

    def _run_lockstep(self) -> None:
        self.lockstep_begin()
        while self.lockstep_poll(0.01):
            pass

    def lockstep_begin(self) -> None:
        self._waiting_for = self.send_feedback()
        self._sent_ns = self.clock()

    def lockstep_poll(self, timeout: float) -> bool:
        """Lockstep: wait (up to ``timeout``) for the torque answering our last feedback
        frame; on it, advance one period and send the next.  False once the run is over."""
        wanted = self._steps_wanted()
        if not self.running or 0 <= wanted <= self.plant.steps:
            return False
        if not self.delivered and not self.watchdog_tripped:
            self._skip_exchange()  # our frame was lost: no reply can come
            self._next_feedback()
            return True
        msg = self.bus.recv(timeout)
        now = self.clock()
        was_tripped = self.watchdog_tripped
        echo = self.handle(msg, now) if msg is not None else -1
        if echo == -2 and not was_tripped:
            self._skip_exchange()  # the reply was lost on the bus
            self._next_feedback()
            return True
        if echo < 0 or echo != self._waiting_for:
            limit = self.cfg.handshake_ms if self.watchdog_tripped else self.cfg.lockstep_resend_ms
            if now - self._sent_ns > limit * 1e6:
                self._next_feedback()  # same state, new counter
            return True
        if not was_tripped:
            self._step_lockstep()  # the torque computed from exactly this state
        # (after the handshake reply, step 0 starts with a frame saying the plant is live)
        self._next_feedback()
        return True

    def _next_feedback(self) -> None:
        self._waiting_for = self.send_feedback()
        self._sent_ns = self.clock()

    def _step_lockstep(self) -> None:
        self._record(0.0, 0)
        self._advance()
        if self.plant.steps % self.status_every == 0:
            self.send_status()

    def _skip_exchange(self) -> None:
        """A lost frame: the drive holds its last torque for the period (zero-order hold)."""
        self.skipped_exchanges += 1
        self._step_lockstep()

    # ------------------------------------------------------------------ results
    def summary(self) -> dict[str, Any]:
        return {
            "role": "plant",
            "mode": "lockstep" if self.cfg.lockstep else "realtime",
            "model": self.cfg.plant.model,
            "steps": self.plant.steps,
            "sim_time_s": self.plant.t,
            "encoder_to_torque_latency_us": percentiles(self.latency.column("latency_us")),
            "wake_lateness_us": percentiles(self.log.column("lateness_us")),
            "torque_frames_accepted": self.rx_torque.accepted,
            "torque_frames_lost": self.rx_torque.lost,
            "rejected": {Status(i).name: n + self.rx_operator.rejected[i]
                         for i, n in enumerate(self.rx_torque.rejected) if i}
            | {"UNKNOWN_ID": self.unknown, "NOT_DATA": self.not_data},
            "watchdog_trips": self.watchdog_trips,
            "skipped_periods": self.skipped_periods,
            "skipped_exchanges": self.skipped_exchanges,
            "faults_active": self.cfg.faults.active_names(self.cfg.plant.encoder_noise_counts,
                                                          self.cfg.plant.torque_limit > 0),
            "faults_injected": dict(self.injector.counts),
            "estopped": self.estopped,
            "send_errors": self.send_errors,
            "realtime": self.realtime_report,
            "cpu_percent_of_one_core": round(self.cpu.percent(), 1),
            "log_rows_dropped": self.log.dropped + self.latency.dropped,
            "config": to_dict(self.cfg),
        }

    def save(self, run_dir: str | Path) -> None:
        d = Path(run_dir)
        d.mkdir(parents=True, exist_ok=True)
        self.log.save_csv(d / "plant_trace.csv")
        write_json_atomic(d / "plant_summary.json", self.summary())

