"""The controller's CAN node: configure once, then read -> update -> write -> sleep.

Everything is built in ``__init__`` (codec, law, buffers, logs) before the first frame is
sent.  The loop itself only drains the bus, steps the pure core, encodes one torque frame
and sleeps to the next absolute deadline; missed deadlines are skipped and counted, never
made up in a burst.  In lockstep mode the loop is driven by feedback frames instead of a
clock (the plant advances one period per torque frame), which makes whole runs over a real
bus repeatable to the bit.

Safety: torques are clamped by the law to the actuator limits and by the codec to the DBC
range; stale feedback, a CRC-error run, a counter jump or a non-finite value faults the
controller (zero torque, enable off) until an operator command; an e-stop latches; on exit,
whatever the reason, a zero-torque frame with enable off is sent.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import can
import numpy as np

from controller.config import ControllerConfig
from controller.core import ControllerCore
from controller.laws import Workspace
from uwarm_common.codec import Codec, Receiver, Status, Transmitter
from uwarm_common.config import to_dict
from uwarm_common.protocol import (
    LAW_IDS,
    LAW_NAMES,
    OPERATOR_RESYNC_NS,
    FaultReason,
    LawId,
    OpCommand,
    State,
    check_protocol,
)
from uwarm_common.timing import (
    CpuMeter,
    CycleLog,
    histogram,
    now_ns,
    percentiles,
    realtime_privileges,
    sleep_until,
    write_json_atomic,
)

TRACE_COLUMNS = ("t", "cycle", "q1", "q2", "qd1", "qd2", "q1d", "q2d", "tau1", "tau2",
                 "s1", "s2", "kfuzz1", "kfuzz2", "state")
LOCKSTEP_FEEDBACK_TIMEOUT_S = 1.0
REHEARSAL_NS = 80_000  # time allowed for the cache-warming rehearsal before the spin tail


class ControllerNode:
    def __init__(self, cfg: ControllerConfig, bus: can.BusABC, codec: Codec,
                 capacity: int | None = None, clock: Callable[[], int] = now_ns,
                 sleep: Callable[[int, int], None] = sleep_until,
                 run_dir: str | Path | None = None) -> None:
        check_protocol(codec)
        self.cfg = cfg
        self.bus = bus
        self.codec = codec
        self.clock = clock
        self.sleep = sleep
        self.period_ns = round(1e9 / cfg.rate_hz)
        self.stale_ns = cfg.feedback_timeout_periods * self.period_ns  # older feedback: FAULT
        cpr = codec.encoder_counts_per_rev("ENCODER_FEEDBACK", "Encoder_Joint1")
        self.core = ControllerCore(cfg.law, cfg.nominal, cfg.trajectory, cfg.period, cpr,
                                   cfg.velocity_bandwidth_hz)
        self.laws = {name: replace(cfg.law, law=name) for name in LAW_NAMES.values()}
        # receive streams
        self.rx_encoder = Receiver(codec["ENCODER_FEEDBACK"], cfg.counter_max_delta)
        self.rx_operator = Receiver(codec["OPERATOR_COMMAND"], 14, OPERATOR_RESYNC_NS)
        enc = codec["ENCODER_FEEDBACK"]
        self.i_enc_counter = enc.index("Encoder_Counter")
        self.i_enc_j1, self.i_enc_j2 = enc.index("Encoder_Joint1"), enc.index("Encoder_Joint2")
        self.i_enc_wd = enc.index("Encoder_WatchdogTripped")
        self.i_enc_fault = enc.index("Encoder_PlantFault")
        op = codec["OPERATOR_COMMAND"]
        self.i_op_cmd, self.i_op_law = op.index("OpCmd_Command"), op.index("OpCmd_Law")
        self.encoder_id = enc.frame_id
        self.operator_id = op.frame_id
        self.ignored_ids = {codec[n].frame_id for n in ("TORQUE_COMMAND", "CONTROLLER_STATUS",
                                                        "CONTROLLER_SURFACE",
                                                        "CONTROLLER_TRACKING", "PLANT_STATUS")}
        # transmit streams: one preallocated Message each, data mutated in place
        self.tx_torque = Transmitter(codec["TORQUE_COMMAND"])
        self.tx_status = Transmitter(codec["CONTROLLER_STATUS"])
        self.tx_surface = Transmitter(codec["CONTROLLER_SURFACE"])
        self.tx_tracking = Transmitter(codec["CONTROLLER_TRACKING"])
        tq = codec["TORQUE_COMMAND"]
        self.i_tq_echo = tq.index("TorqueCmd_EchoCounter")
        self.i_tq_j1, self.i_tq_j2 = tq.index("TorqueCmd_Joint1"), tq.index("TorqueCmd_Joint2")
        self.i_tq_en = tq.index("TorqueCmd_Enable")
        self.msgs = {tx: can.Message(arbitration_id=tx.codec.frame_id, is_extended_id=False,
                                     data=bytearray(tx.codec.length))
                     for tx in (self.tx_torque, self.tx_status, self.tx_surface,
                                self.tx_tracking)}
        self._i_status = self.tx_status.codec.indices(
            "CtrlStatus_State", "CtrlStatus_Law", "CtrlStatus_FaultReason", "CtrlStatus_Overruns",
            "CtrlStatus_Rejected")
        self._i_surface = self.tx_surface.codec.indices(
            "CtrlSurface_S1", "CtrlSurface_S2", "CtrlSurface_Kfuzz1", "CtrlSurface_Kfuzz2")
        self._i_tracking = self.tx_tracking.codec.indices(
            "CtrlTracking_E1", "CtrlTracking_E2", "CtrlTracking_Time",
            "CtrlTracking_TrajectoryRunning")
        self.status_every = max(1, round(cfg.status_period_ms * 1e-3 * cfg.rate_hz))
        # state
        self.state = State.INIT
        self.fault = FaultReason.NONE
        self.law_id = LAW_IDS[cfg.law.law]
        self.trajectory_running = True
        self.ref_time_cycles = 0  # reference time in periods since activation
        self.fresh = False
        self.feedback_counter = -1
        self.feedback_arrival_ns = 0
        self.used_counter = -1  # feedback counter the law last stepped on
        self.auto_enabled = False
        self.torque1 = 0.0
        self.torque2 = 0.0
        self.crc_run = 0
        self.overruns = 0
        self.cycles = 0
        self.sent_torque_frames = 0
        self.send_errors = 0
        self.phase_shift_ns = 0
        self.events: list[dict[str, Any]] = []  # state changes (rare; not per cycle)
        self.running = True
        self.cpu = CpuMeter()
        self.realtime_report: dict[str, str] = {}
        # logs, preallocated
        if capacity is None:
            seconds = cfg.duration_s if cfg.duration_s > 0 else 600.0
            capacity = int(seconds * cfg.rate_hz) + 1000
        d = Path(run_dir) if run_dir else None
        self.timing = CycleLog(capacity, backing=d / "controller_timing.partial.npy" if d else None)
        self.trace = CycleLog(capacity, TRACE_COLUMNS,
                              backing=d / "controller_trace.partial.npy" if d else None)
        self._offset_ns = time.time_ns() - now_ns()
        self._last_feedback_ns = clock()
        self._prev_wake = 0
        self._scratch_ws = Workspace()  # for cache warming only

    # ---------------------------------------------------------------- read
    def _arrival_ns(self, msg: can.Message) -> int:
        ts = msg.timestamp
        if ts:
            return int(ts * 1e9) - self._offset_ns
        return self.clock()

    def handle(self, msg: can.Message) -> int:
        """Dispatch one received frame.  Returns 1 if it was rejected, else 0."""
        if msg.is_error_frame or msg.is_remote_frame or msg.is_fd or msg.is_extended_id:
            self.rx_encoder.rejected[Status.NOT_DATA] += 1
            return 1
        fid = msg.arbitration_id
        if fid == self.encoder_id:
            status = self.rx_encoder.accept(msg.data)
            if status == Status.OK:
                self.fresh = True
                self.crc_run = 0
                self.feedback_counter = int(self.rx_encoder.values[self.i_enc_counter])
                self.feedback_arrival_ns = self._arrival_ns(msg)
                return 0
            if status == Status.BAD_CRC:
                self.crc_run += 1
                if self.crc_run >= self.cfg.crc_error_limit:
                    self._fault(FaultReason.CRC_ERRORS)
            elif status == Status.COUNTER_JUMP:
                self._fault(FaultReason.COUNTER_JUMP)
            return 1
        if fid == self.operator_id:
            status = self.rx_operator.accept(msg.data, self.clock())
            if status == Status.OK:
                self._operator(int(self.rx_operator.values[self.i_op_cmd]),
                               int(self.rx_operator.values[self.i_op_law]))
                return 0
            return 1
        if fid in self.ignored_ids:
            return 0  # other nodes' traffic, and our own echo on some interfaces
        self.rx_encoder.rejected[Status.UNKNOWN_ID] += 1
        return 1

    def rejected_total(self) -> int:
        return sum(self.rx_encoder.rejected) + sum(self.rx_operator.rejected)

    # ---------------------------------------------------------------- state machine
    def _event(self, what: str) -> None:
        self.events.append({"cycle": self.cycles, "t_ns": self.clock(), "event": what,
                            "state": self.state.name, "fault": self.fault.name})

    def _set_state(self, state: State) -> None:
        if state != self.state:
            self.state = state
            self._event(f"state -> {state.name}")

    def _fault(self, reason: FaultReason) -> None:
        if self.state in (State.ACTIVE, State.READY):
            self.fault = reason
            self._set_state(State.FAULT)

    def _activate(self) -> None:
        self.core.reset()
        self.ref_time_cycles = 0
        self.used_counter = -1
        self.fault = FaultReason.NONE
        self._set_state(State.ACTIVE)

    def _operator(self, command: int, law: int) -> None:
        if command == OpCommand.ESTOP:
            self._set_state(State.ESTOP)
        elif command == OpCommand.RESET:
            if self.state in (State.FAULT, State.ESTOP):
                self.fault = FaultReason.NONE
                self._set_state(State.READY)
        elif command == OpCommand.ENABLE:
            if self.state in (State.READY, State.FAULT) and self._feedback_healthy():
                self._activate()
        elif command == OpCommand.DISABLE:
            if self.state == State.ACTIVE:
                self._set_state(State.READY)
        elif command == OpCommand.SELECT_LAW:
            if law in LAW_NAMES and self.state != State.ACTIVE:  # never switch mid-motion
                self.law_id = LawId(law)
                self.core.set_law(self.laws[LAW_NAMES[LawId(law)]])
                self._event(f"law -> {LAW_NAMES[LawId(law)]}")
        elif command == OpCommand.START_TRAJECTORY:
            self.trajectory_running = True
        elif command == OpCommand.STOP_TRAJECTORY:
            self.trajectory_running = False

    def _feedback_healthy(self) -> bool:
        if self.feedback_counter < 0:
            return False
        if self.cfg.lockstep:
            return True
        return self.clock() - self.feedback_arrival_ns <= self.stale_ns

    # ---------------------------------------------------------------- update + write
    def update(self, now: int) -> None:
        """Health checks, state transitions, and the law on the newest feedback."""
        values = self.rx_encoder.values
        if self.state == State.INIT and self.fresh:
            self._set_state(State.READY)
        if self.state == State.READY and self.cfg.enable_on_start and self.fresh \
                and values[self.i_enc_wd] == 0 and not self.auto_enabled:
            self.auto_enabled = True
            self._activate()
        if self.state == State.ACTIVE:
            if values[self.i_enc_fault]:
                self._fault(FaultReason.PLANT_FAULT)
            elif not self.cfg.lockstep and now - self.feedback_arrival_ns > self.stale_ns:
                self._fault(FaultReason.FEEDBACK_STALE)
        if self.state == State.ACTIVE and self.fresh:
            # feedback periods since the frame the law last used (> 1 after lost frames)
            steps = (self.feedback_counter - self.used_counter) & 0xF \
                if self.used_counter >= 0 else 1
            self.used_counter = self.feedback_counter
            if self.trajectory_running:
                self.ref_time_cycles += steps if self.ref_time_cycles else 1
            t = (self.ref_time_cycles - 1) * self.cfg.period
            tau = self.core.from_counts(t, values[self.i_enc_j1], values[self.i_enc_j2],
                                        max(1, steps))
            if self.core.ws.non_finite:
                self._fault(FaultReason.NON_FINITE)
            self.torque1, self.torque2 = tau[0], tau[1]
        if self.state != State.ACTIVE:
            self.torque1 = self.torque2 = 0.0

    def write(self) -> None:
        tx = self.tx_torque
        v = tx.values
        active = self.state == State.ACTIVE
        v[self.i_tq_j1] = self.torque1 if active else 0.0
        v[self.i_tq_j2] = self.torque2 if active else 0.0
        v[self.i_tq_en] = 1.0 if active else 0.0
        v[self.i_tq_echo] = self.feedback_counter if self.feedback_counter >= 0 else 0
        self._send(tx)
        self.sent_torque_frames += 1
        if self.cycles % self.status_every == 0:
            self._send_status()

    def _send(self, tx: Transmitter) -> None:
        msg = self.msgs[tx]
        msg.data[:] = tx.pack()
        try:
            self.bus.send(msg)
        except can.CanError:
            self.send_errors += 1  # counted; a bus that keeps failing stales the plant

    def _send_status(self) -> None:
        st = self.tx_status.values
        i_state, i_law, i_fault, i_over, i_rej = self._i_status
        st[i_state], st[i_law], st[i_fault] = int(self.state), int(self.law_id), int(self.fault)
        st[i_over], st[i_rej] = self.overruns, self.rejected_total()
        self._send(self.tx_status)
        ws = self.core.ws
        sf = self.tx_surface.values
        i_s1, i_s2, i_k1, i_k2 = self._i_surface
        sf[i_s1], sf[i_s2], sf[i_k1], sf[i_k2] = ws.s[0], ws.s[1], ws.kfuzz[0], ws.kfuzz[1]
        self._send(self.tx_surface)
        tr = self.tx_tracking.values
        i_e1, i_e2, i_t, i_run = self._i_tracking
        tr[i_e1], tr[i_e2] = ws.e[0], ws.e[1]
        tr[i_t] = max(0, self.ref_time_cycles - 1) * self.cfg.period
        tr[i_run] = 1 if self.trajectory_running else 0
        self._send(self.tx_tracking)

    def _record(self, t_read: int, t_update: int, t_write: int, t_end: int, deadline: int,
                wake: int, prev_wake: int, missed: int, rejected: int) -> None:
        r = self.timing.row()
        if r is not None:
            r[0] = self.cycles
            r[1] = deadline
            r[2] = wake
            r[3] = (wake - deadline) * 1e-3
            r[4] = (wake - prev_wake) * 1e-3 if prev_wake else math.nan
            r[5] = (t_update - t_read) * 1e-3
            r[6] = (t_write - t_update) * 1e-3
            r[7] = (t_end - t_write) * 1e-3
            r[8] = (t_end - t_read) * 1e-3
            r[9] = (wake - self.feedback_arrival_ns) * 1e-3 if self.feedback_counter >= 0 \
                else math.nan
            r[10] = self.feedback_counter if self.fresh else -1
            r[11] = missed
            r[12] = rejected
            r[13] = int(self.state)
        if self.state == State.ACTIVE and self.fresh:
            tr = self.trace.row()
            if tr is not None:
                core, ws = self.core, self.core.ws
                tr[0] = (self.ref_time_cycles - 1) * self.cfg.period
                tr[1] = self.cycles
                tr[2], tr[3], tr[4], tr[5] = core.q[0], core.q[1], core.qd[0], core.qd[1]
                tr[6], tr[7] = core.ref[0], core.ref[1]
                tr[8], tr[9] = ws.tau[0], ws.tau[1]
                tr[10], tr[11], tr[12], tr[13] = ws.s[0], ws.s[1], ws.kfuzz[0], ws.kfuzz[1]
                tr[14] = int(self.state)

    # ---------------------------------------------------------------- loops
    def stop(self, *_: object) -> None:
        self.running = False

    def run(self) -> None:
        with realtime_privileges(self.cfg.realtime) as self.realtime_report:
            self.cpu.start()
            try:
                (self._run_lockstep if self.cfg.lockstep else self._run_realtime)()
            finally:
                self.shutdown_output()

    def _rehearse(self) -> None:
        core = self.core
        core.law.step(self._scratch_ws, core.q[0], core.q[1], core.qd[0], core.qd[1],
                      core.ref, self.cfg.period)

    def _drain(self) -> int:
        """Handle every frame waiting on the bus; returns how many were rejected."""
        rejected = 0
        msg = self.bus.recv(0.0)
        while msg is not None:
            rejected += self.handle(msg)
            msg = self.bus.recv(0.0)
        return rejected

    def _max_cycles(self) -> int:
        return round(self.cfg.duration_s * self.cfg.rate_hz) if self.cfg.duration_s > 0 else -1

    def _run_realtime(self) -> None:
        period = self.period_ns
        spin = self.cfg.realtime.spin_us * 1000 if self.cfg.realtime.enabled else 0
        start = self.clock() + period
        k = 0
        prev_wake = 0
        max_cycles = self._max_cycles()
        clock = self.clock
        phase_lock = self.cfg.phase_lock
        target = int(self.cfg.phase_target_us * 1000)
        warm = self.cfg.realtime.warm_cache
        rejected = 0
        while self.running and (max_cycles < 0 or self.cycles < max_cycles):
            deadline = start + k * period + self.phase_shift_ns
            if warm and spin:
                # Cache warming: other processes evict the law's code and data while we
                # sleep, which doubles its cost after the wake.  Rehearse the step on a
                # scratch workspace just before the spin tail (no effect on state).
                self.sleep(deadline - spin - REHEARSAL_NS, 0)
                self._rehearse()
            self.sleep(deadline, spin)
            wake = clock()
            rejected += self._drain()
            t_update = clock()
            self.update(t_update)
            t_write = clock()
            self.write()
            t_end = clock()
            missed = 0
            next_deadline = start + (k + 1) * period + self.phase_shift_ns
            if t_end > next_deadline:  # overrun: skip the periods already lost, no burst
                missed = (t_end - next_deadline) // period + 1
                self.overruns += missed
            self._record(wake, t_update, t_write, t_end, deadline, wake, prev_wake, missed,
                         rejected)
            if phase_lock and self.fresh:
                # SYNC-consumer style PLL: move the wake so it lands `target` after arrival
                error = (wake - self.feedback_arrival_ns) - target
                step = max(-20_000, min(20_000, error // 8))
                self.phase_shift_ns -= step
            # Off the critical path: our own echoes (multicast loops them back) and status
            # traffic are drained now, so the read after the next wake sees little but the
            # new feedback.  A feedback frame arriving already is fresh for the next cycle.
            self.fresh = False
            rejected = self._drain()
            prev_wake = wake
            k += 1 + missed
            self.cycles += 1
            if self.cycles % 1000 == 0:
                self._offset_ns = time.time_ns() - now_ns()

    def _run_lockstep(self) -> None:
        while self.lockstep_poll(0.05):
            pass

    def lockstep_poll(self, timeout: float) -> bool:
        """Lockstep: handle at most one frame; compute and answer if it was fresh feedback.

        Returns False once the run is over.  The node's own loop calls this with a blocking
        timeout; an in-process runner can interleave it with the plant's, timeout 0."""
        max_cycles = self._max_cycles()
        if not self.running or 0 <= max_cycles <= self.cycles:
            return False
        msg = self.bus.recv(timeout)
        wake = self.clock()
        if msg is None:
            if self.state == State.ACTIVE and \
                    wake - self._last_feedback_ns > LOCKSTEP_FEEDBACK_TIMEOUT_S * 1e9:
                self._fault(FaultReason.FEEDBACK_STALE)
            if timeout > 0:
                self._send_status()  # idle heartbeat: the operator sees we are alive
            return True
        self.fresh = False
        rejected = self.handle(msg)
        if not self.fresh:
            return True
        self._last_feedback_ns = wake
        t_update = self.clock()
        self.update(t_update)
        t_write = self.clock()
        self.write()
        t_end = self.clock()
        self._record(wake, t_update, t_write, t_end, wake, wake, self._prev_wake, 0, rejected)
        self._prev_wake = wake
        self.cycles += 1
        return True

    def shutdown_output(self) -> None:
        """Zero torque with enable off, whatever brought us here."""
        self.torque1 = self.torque2 = 0.0
        if self.state == State.ACTIVE:
            self.state = State.READY
            self._event("shutdown: state -> READY")
        for _ in range(3):  # a lost frame must not leave the drives on
            self.write()

    # ---------------------------------------------------------------- results
    def summary(self) -> dict[str, Any]:
        col = self.timing.column
        table = self.timing.table()
        lyap = self.core.ws
        fresh = col("feedback_counter") >= 0 if table.size else np.array([], dtype=bool)
        return {
            "role": "controller",
            "mode": "lockstep" if self.cfg.lockstep else "realtime",
            "rate_hz": self.cfg.rate_hz,
            "law": LAW_NAMES[self.law_id],
            "cycles": self.cycles,
            "overruns_missed_cycles": self.overruns,
            "final_state": self.state.name,
            "fault": self.fault.name,
            "realtime": self.realtime_report,
            "cpu_percent_of_one_core": round(self.cpu.percent(), 1),
            "phase_lock": self.cfg.phase_lock,
            "timing_us": {
                "wake_lateness": percentiles(col("lateness_us")),
                "period": percentiles(col("period_us")),
                "exec": percentiles(col("exec_us")),
                "read": percentiles(col("read_us")),
                "update": percentiles(col("update_us")),
                "write": percentiles(col("write_us")),
                "feedback_age": percentiles(col("feedback_age_us")[fresh]) if table.size
                else {"n": 0},
            },
            "wake_lateness_histogram": histogram(col("lateness_us")),
            "frames": {
                "encoder_accepted": self.rx_encoder.accepted,
                "encoder_lost": self.rx_encoder.lost,
                "operator_accepted": self.rx_operator.accepted,
                "rejected": {Status(i).name: n + self.rx_operator.rejected[i]
                             for i, n in enumerate(self.rx_encoder.rejected) if i},
                "torque_sent": self.sent_torque_frames,
                "send_errors": self.send_errors,
                "cycles_without_fresh_feedback": int(np.sum(~fresh)) if table.size else 0,
            },
            "lyapunov": {"checked": lyap.lyapunov_checked,
                         "violations": lyap.lyapunov_violations},
            "log_rows_dropped": self.timing.dropped + self.trace.dropped,
            "events": self.events[:200],
            "config": to_dict(self.cfg),
        }

    def save(self, run_dir: str | Path) -> None:
        d = Path(run_dir)
        d.mkdir(parents=True, exist_ok=True)
        self.timing.save_csv(d / "controller_timing.csv")
        self.trace.save_csv(d / "controller_trace.csv")
        write_json_atomic(d / "controller_summary.json", self.summary())

