"""The controller process, wired: I/O + supervisor + core + runner + logs.

Everything is built here, before the first frame is sent (codec, law, buffers, logs).  Per
cycle the runner calls ``read`` (the I/O hands over ``Inputs``: the newest ``Sample``,
operator commands with their verdicts; controller.contract), ``update``
(``Supervisor.step`` decides; the core steps the law on the sample, or, while the torque is
off in real time, only its velocity estimate), ``write`` (the ``Outputs``: one torque frame,
status frames at 100 Hz) and ``record``.  In lockstep a fresh feedback frame makes a cycle
due instead of a clock.  The node sets or clears nothing of its I/O.

Safety: torques are clamped by the law to the actuator limits and by the codec to the DBC
range; stale feedback, a CRC-error run, a counter jump or a non-finite value faults the
controller (zero torque, enable off) until an operator command; an e-stop latches; on exit,
whatever the reason, zero-torque frames with enable off are sent.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can
import numpy as np

from controller.cia402_hardware import DriveSetupError
from controller.config import ControllerConfig
from controller.contract import ControllerIO, Inputs, Outputs, Sample
from controller.core import ControllerCore
from controller.hardware import ControllerHardware
from controller.laws import LawParams, by_wire_id, registry, wire_id
from controller.safety import LagMeter, MotionGuard, StallLog
from controller.sampling import Sampling
from controller.supervisor import LOCKSTEP_FEEDBACK_TIMEOUT_NS, Decision, Supervisor
from uwarm_common.codec import Codec
from uwarm_common.config import to_dict
from uwarm_common.frames import ControllerStatus, check_torque_limits
from uwarm_common.protocol import (
    FaultReason,
    Refusal,
    State,
    check_law_tables,
    check_protocol,
)
from uwarm_common.runlog import (
    PARTIAL_SUFFIX,
    FrameBytes,
    RecordLog,
    record_fields,
    save_outputs,
)
from uwarm_common.runner import CycleTimes, Runner
from uwarm_common.secoc import operator_key
from uwarm_common.secured import check_profile_choice
from uwarm_common.timing import (
    CpuMeter,
    histogram,
    now_ns,
    percentiles,
    realtime_privileges,
    sleep_until,
)

if TYPE_CHECKING:
    from controller.xcp import CycleHook

# Lockstep: the plant is gone after LOCKSTEP_FEEDBACK_TIMEOUT_NS spent waiting for its
# feedback (the supervisor's rule).  Counted in time the node really waited (each poll at
# most its own timeout plus a slack), not wall time: a stalled machine (a loaded host, an
# emulator, 13 s measured) freezes both nodes alike and is no silence of the plant.
LOCKSTEP_POLL_SLACK_NS = 100_000_000
__all__ = ["LOCKSTEP_FEEDBACK_TIMEOUT_NS", "ControllerNode"]
REHEARSAL_NS = 80_000  # time allowed for the cache-warming rehearsal before the spin tail

NAN = math.nan
# module names for the per-cycle checks: an enum member's lookup costs ~1 us here
_ACTIVE = State.ACTIVE
_STOPPED = (State.FAULT, State.ESTOP)
NOTHING = Inputs(None, (), FaultReason.NONE, False, 0)  # before the first read


@dataclass(slots=True)
class ControllerCycle:
    """One row of controller_timing.csv per cycle."""

    cycle: float = NAN
    deadline_ns: float = NAN
    wake_ns: float = NAN
    lateness_us: float = NAN
    period_us: float = NAN
    read_us: float = NAN
    update_us: float = NAN
    write_us: float = NAN
    exec_us: float = NAN
    feedback_age_us: float = NAN
    feedback_counter: float = NAN
    missed: float = NAN
    rejected: float = NAN
    state: float = NAN


@dataclass(slots=True)
class ControllerSample:
    """One row of controller_trace.csv per cycle the law stepped on fresh feedback."""

    t: float = NAN
    cycle: float = NAN
    q1: float = NAN
    q2: float = NAN
    qd1: float = NAN
    qd2: float = NAN
    q1d: float = NAN
    q2d: float = NAN
    tau1: float = NAN
    tau2: float = NAN
    s1: float = NAN
    s2: float = NAN
    kfuzz1: float = NAN
    kfuzz2: float = NAN
    state: float = NAN


class ControllerNode:
    def __init__(self, cfg: ControllerConfig, bus: can.BusABC, codec: Codec,
                 clock: Callable[[], int] = now_ns,
                 sleep: Callable[[int, int], None] = sleep_until,
                 run_dir: str | Path | None = None,
                 hardware: Callable[[], ControllerIO] | None = None,
                 frame_key: bytes | None = None) -> None:
        """``hardware``: builds another profile's I/O (default: the DBC profile's);
        ``frame_key``: the secured CAN FD profile's key (its DBC's cyclic frames are FD)."""
        check_protocol(codec)
        if hardware is None:
            check_profile_choice(codec, frame_key is not None)
            check_torque_limits(codec, cfg.law.tau_max)
        check_law_tables(codec)
        self.cfg = cfg
        self.clock = clock
        self.period_ns = round(1e9 / cfg.rate_hz)
        self.period = cfg.period  # [s], read once (a property of the config)
        self.stalls = StallLog(self.period_ns, round(cfg.stall_limit_ms * 1e6))
        self.motion = MotionGuard(cfg.max_tracking_error_rad,
                                  round(cfg.max_saturation_ms * 1e-3 * cfg.rate_hz),
                                  cfg.law.tau_max, round(cfg.max_approach_s * cfg.rate_hz))
        self.lag = LagMeter(cfg.rate_hz, cfg.plant_lag_limit_ms_per_s)
        self.origin_ns = 0  # the run's start (times in the summary are relative to it)
        d = Path(run_dir) if run_dir else None
        self.timing = RecordLog(record_fields(ControllerCycle),
                                d / f"controller_timing{PARTIAL_SUFFIX}" if d else None)
        self.trace = RecordLog(record_fields(ControllerSample),
                               d / f"controller_trace{PARTIAL_SUFFIX}" if d else None)
        # every torque frame sent, byte-exact (the plant logs those it accepted)
        self.torque_tx = RecordLog(record_fields(FrameBytes),
                                   d / f"controller_torque_tx{PARTIAL_SUFFIX}" if d else None)
        self.hw: ControllerIO = hardware() if hardware else ControllerHardware(
            bus, codec, cfg.counter_max_delta, cfg.crc_error_limit, clock,
            key=operator_key(cfg.key_file), frame_key=frame_key, sampling=Sampling.of(cfg),
            torque_log=self.torque_tx)
        self.phase_lock = cfg.phase_lock and self.hw.phase_lockable
        self.setup_error = ""
        self.bus = bus
        self.core = ControllerCore.of(cfg, self.hw.counts_per_rev)
        self.laws = {e.wire_id: e.name for e in registry().values()}
        self.sup = Supervisor(cfg.enable_on_start, frozenset(self.laws), wire_id(cfg.law.law),
                              realtime=not cfg.lockstep,
                              stale_after=cfg.feedback_timeout_periods, lag=self.lag)
        rt = cfg.realtime
        spin = rt.spin_us * 1000 if rt.enabled else 0
        self.runner = Runner(self.period_ns, clock=clock, sleep=sleep, spin_ns=spin,
                             rehearse=self._rehearse if rt.warm_cache else None,
                             rehearsal_ns=REHEARSAL_NS)
        self.max_cycles = round(cfg.duration_s * cfg.rate_hz) if cfg.duration_s > 0 else -1
        self.cycle_row = ControllerCycle()
        self.sample_row = ControllerSample()
        self.status = ControllerStatus()
        self.status_every = max(1, round(cfg.status_period_ms * 1e-3 * cfg.rate_hz))
        self.phase_ns = 0  # phase-lock shift of the deadlines
        self.phase_target_ns = int(cfg.phase_target_us * 1000)
        self.torque1 = self.torque2 = 0.0
        self.inputs = NOTHING  # this cycle's, as the I/O read them
        self.last_sample: Sample | None = None  # the newest sample ever read
        self.rejected = 0  # frames rejected since the last record
        self.stepped = False  # the law ran this cycle
        self._prev_wake = 0
        self._waited_ns = 0  # lockstep: time spent waiting since the last feedback frame
        self._idle_status_ns = 0
        self._published = State.INIT  # the state the last status frame carried
        self.cpu = CpuMeter()
        self.realtime_report: dict[str, str] = {}
        self.stop_reason = ""
        self.xcp: CycleHook | None = None  # --xcp: attached by the CLI (controller.xcp.link)

    # ------------------------------------------------------------------ the cycle
    def read(self, now: int) -> None:
        stall = self.stalls.wake(self._prev_wake, now)
        if stall and self.stalls.exceeds_limit(stall):
            self.sup.overran(now)
        self.inputs = inputs = self.hw.read(now)
        if inputs.sample is not None:
            self.last_sample = inputs.sample
        self.rejected += inputs.rejected

    def _apply(self, decision: Decision) -> None:
        """What the supervisor decided the core must do."""
        if decision.law is not None:
            self.core.set_law(replace(self.core.law_params, law=self.laws[decision.law]))
        if decision.activated:
            self.motion.reset()
            self.core.start()

    def update(self, now: int) -> None:
        decision = self.sup.step(now, self.inputs)
        if decision.activated or decision.law is not None:
            self._apply(decision)
        fb = self.inputs.sample
        self.stepped = False
        if self.sup.state == _ACTIVE and fb is not None:
            sup, ws = self.sup, self.core.ws
            tau = self.core.step(fb, True, fb.latency(now), sup.trajectory_running)
            sup.law_stepped(ws.non_finite, self.motion.check(ws.e[0], ws.e[1], tau[0], tau[1]))
            self.torque1, self.torque2 = tau[0], tau[1]
            self.stepped = True
        elif fb is not None and not self.cfg.lockstep and decision.healthy:
            # Torque off, and the real-time plant runs on the wall clock: the arm moves on
            # its own (from the plant's start until ENABLE).  The estimate follows it, so it
            # is not wrong by that motion when the law starts.  (In lockstep the plant's
            # time waits for the controller, differently per profile: not here.)
            self.core.step(fb, False, fb.latency(now))
        elif not decision.healthy:
            self.core.lost()  # a gap: the estimate starts afresh on the next sample
        if self.sup.state != _ACTIVE:
            self.torque1 = self.torque2 = 0.0

    def apply_params(self, params: LawParams) -> None:
        """Calibrated law params (e.g. XCP), between two cycles: the next step uses them."""
        self.core.use_params(params)

    def write(self, now: int) -> None:
        state = self.sup.state
        active = state == _ACTIVE
        status = None
        if self.runner.cycles % self.status_every == 0 or state != self._published:
            status = self._status()  # a state change goes out at once, not at the next period
        self.hw.write(now, Outputs(self.torque1 if active else 0.0,
                                   self.torque2 if active else 0.0, active,
                                   state in _STOPPED, status,
                                   int(self.sup.last_refusal)))

    def send_status(self) -> None:
        """The status frames alone (not in a cycle's ``write``)."""
        self.hw.publish(self._status(), int(self.sup.last_refusal))

    def _status(self) -> ControllerStatus:
        self._published = self.sup.state
        st, sup, ws = self.status, self.sup, self.core.ws
        st.state, st.law, st.fault = int(sup.state), sup.law, int(sup.fault)
        st.overruns = self.runner.missed  # ``rejected``: the I/O's count, filled in there
        st.s1, st.s2, st.kfuzz1, st.kfuzz2 = ws.s[0], ws.s[1], ws.kfuzz[0], ws.kfuzz[1]
        st.e1, st.e2 = ws.e[0], ws.e[1]
        st.ref_time = max(0, self.core.ref_cycles - 1) * self.period
        st.trajectory_running = sup.trajectory_running
        return st

    def record(self, c: CycleTimes) -> None:
        last, fresh = self.last_sample, self.inputs.sample
        r = self.cycle_row
        r.cycle = self.runner.cycles
        r.deadline_ns, r.wake_ns = c.deadline, c.wake
        r.lateness_us = (c.wake - c.deadline) * 1e-3
        r.period_us = (c.wake - self._prev_wake) * 1e-3 if self._prev_wake else math.nan
        r.read_us = (c.read_done - c.wake) * 1e-3
        r.update_us = (c.update_done - c.read_done) * 1e-3
        r.write_us = (c.write_done - c.update_done) * 1e-3
        r.exec_us = (c.write_done - c.wake) * 1e-3
        r.feedback_age_us = (c.wake - last.arrival_ns) * 1e-3 if last else math.nan
        r.feedback_counter = fresh.counter if fresh else -1
        r.missed = c.missed
        r.rejected = self.rejected
        r.state = int(self.sup.state)
        self.timing.append(r)
        self.rejected = 0
        self._prev_wake = c.wake
        if self.stepped:
            core, ws, s = self.core, self.core.ws, self.sample_row
            s.t = core.ref_time
            s.cycle = self.runner.cycles
            s.q1, s.q2, s.qd1, s.qd2 = core.q[0], core.q[1], core.qd[0], core.qd[1]
            s.q1d, s.q2d = core.ref[0], core.ref[1]
            s.tau1, s.tau2 = ws.tau[0], ws.tau[1]
            s.s1, s.s2, s.kfuzz1, s.kfuzz2 = ws.s[0], ws.s[1], ws.kfuzz[0], ws.kfuzz[1]
            s.state = int(self.sup.state)
            self.trace.append(s)
        if self.xcp is not None:  # the cycle boundary: the torque frame is out
            self.xcp.cycle()

    def after(self, now: int) -> None:
        fb = self.inputs.sample
        if self.phase_lock and fb is not None:
            # SYNC-consumer style PLL: move the wake so it lands `target` after arrival
            error = (self._prev_wake - fb.arrival_ns) - self.phase_target_ns
            self.phase_ns -= max(-20_000, min(20_000, error // 8))
        # Off the critical path: our own echoes (multicast loops them back) and status
        # traffic are drained now, so the read after the next wake sees little but the new
        # feedback.  A feedback frame arriving already is fresh for the next cycle.
        self.rejected += self.hw.idle(now)

    def skipped(self, periods: int) -> None:
        pass  # counted by the runner; the law does not make up lost periods

    def finished(self) -> bool:
        if 0 <= self.max_cycles <= self.runner.cycles:
            self.stop_reason = self.stop_reason or "duration reached"
            return True
        error = self.timing.error or self.trace.error or self.torque_tx.error
        if error:
            self.stop_reason = f"log: {error}"
            return True
        return False

    def _rehearse(self) -> None:
        self.core.rehearse()  # the estimate, the bias, the reference, the law: on copies
        self.hw.rehearse()

    # ------------------------------------------------------------------ lockstep
    def begin(self) -> None:
        self._waited_ns = 0
        self.send_status()  # our torque epoch before our first torque frame

    def poll(self, timeout: float) -> bool:
        """Lockstep: one frame; a cycle is due when it was fresh feedback."""
        before = self.clock()
        self.inputs = inputs = self.hw.poll(timeout)
        now = self.clock()
        if inputs.sample is not None:
            self.last_sample = inputs.sample
            self._waited_ns = 0
            return True
        self._waited_ns += min(now - before, int(timeout * 1e9) + LOCKSTEP_POLL_SLACK_NS)
        # an e-stop must not wait for the next feedback
        decision = self.sup.between(now, inputs, self._waited_ns)
        if decision.law is not None:
            self._apply(decision)
        if self.xcp is not None:
            self.xcp.idle()
        if timeout > 0 and now - self._idle_status_ns > 10_000_000:
            self._idle_status_ns = now
            self.send_status()  # idle heartbeat: the operator sees we are alive
        return False

    # ------------------------------------------------------------------ life
    def stop(self, *_: object) -> None:
        self.stop_reason = self.stop_reason or "stopped by signal"
        self.runner.stop()

    def run(self) -> None:
        with realtime_privileges(self.cfg.realtime) as self.realtime_report:
            self.cpu.start()
            self.origin_ns = self.clock()
            try:
                self.hw.configure(self._keep_alive)
            except DriveSetupError as exc:
                self.setup_error = str(exc)
                self.stop_reason = f"drive setup: {exc}"
                return
            self.core.rad_per_count = 2.0 * math.pi / self.hw.counts_per_rev
            try:
                if self.cfg.lockstep:
                    self.runner.run_lockstep(self, 0.05)
                else:
                    self.hw.activate()
                    self.send_status()  # our torque epoch before our first torque frame
                    self.runner.run_realtime(self)
            finally:
                self.shutdown_output()

    def _keep_alive(self) -> bool:
        """While the hardware starts up: the idle status frame (we are alive, in INIT);
        False once we were told to stop."""
        now = self.clock()
        if now - self._idle_status_ns > 10_000_000:
            self._idle_status_ns = now
            self.send_status()
        return self.runner.running

    def shutdown_output(self) -> None:
        """Zero torque with enable off, whatever brought us here."""
        self.sup.now = self.clock()
        self.sup.shutdown()
        self.torque1 = self.torque2 = 0.0
        self.hw.deactivate()
        self.hw.close()
        self.send_status()

    # ------------------------------------------------------------------ results
    def summary(self) -> dict[str, Any]:
        col = self.timing.column
        table = self.timing.table()
        fresh = col("feedback_counter") >= 0 if table.size else np.array([], dtype=bool)
        ws = self.core.ws
        law = by_wire_id(self.sup.law)
        io = self.hw.summary()
        return {
            "role": "controller",
            "mode": "lockstep" if self.cfg.lockstep else "realtime",
            "profile": io["profile"],
            "secured_fd": io["profile"] == "dbc" and io["secured_fd"],
            "setup_error": self.setup_error,
            "rate_hz": self.cfg.rate_hz,
            "law": law.name if law else str(self.sup.law),
            "cycles": self.runner.cycles,
            "overruns_missed_cycles": self.runner.missed,
            "final_state": self.sup.state.name,
            "fault": self.sup.fault.name,
            "stop_reason": self.stop_reason,
            "refusals": {r.name: n for r, n in zip(Refusal, self.sup.refusals, strict=True)
                         if n},
            "realtime": self.realtime_report,
            "cpu_percent_of_one_core": round(self.cpu.percent(), 1),
            "phase_lock": self.phase_lock,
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
            "frames": io["frames"]
            | {"cycles_without_fresh_feedback": int(np.sum(~fresh)) if table.size else 0},
            "lyapunov": {"checked": ws.lyapunov_checked, "violations": ws.lyapunov_violations},
            "samples_spanning_more_periods_than_counted": io["clock_corrected"],
            # did I run? (our own stalls) / was the plant silent, lagging? / sane motion?
            "origin_ns": self.origin_ns,
            "stalls": self.stalls.summary(self.origin_ns),
            "plant_lagging_frames": self.lag.frames,
            "plant_lagging_periods": self.lag.periods,
            "resumes_after_gap": self.core.resume.resumes,
            "motion": {"worst_error_rad": round(self.motion.worst_error, 6),
                       "longest_saturation_ms": self.motion.worst_saturated * 1e3
                       / self.cfg.rate_hz},
            "limits": {"feedback_timeout_periods": self.cfg.feedback_timeout_periods,
                       "stall_limit_ms": self.cfg.stall_limit_ms,
                       "max_tracking_error_rad": self.cfg.max_tracking_error_rad,
                       "max_saturation_ms": self.cfg.max_saturation_ms,
                       "max_approach_s": self.cfg.max_approach_s,
                       "resume_gap_periods": self.cfg.resume_gap_periods,
                       "plant_lag_limit_ms_per_s": self.cfg.plant_lag_limit_ms_per_s},
            "log_rows_dropped": self.timing.dropped + self.trace.dropped
            + self.torque_tx.dropped,
            "log_error": self.timing.error or self.trace.error or self.torque_tx.error,
            "events": self.sup.events,  # every state change; refusals: a bounded share
            "events_not_logged": self.sup.events_not_logged,
            "config": to_dict(self.cfg),
            "xcp": self.xcp.summary() if self.xcp is not None else None,
        }

    def save(self, run_dir: str | Path) -> None:
        """The CSVs, then the summary; never raises (a full disk: see runlog.save_outputs)."""
        if self.xcp is not None:
            self.xcp.close()
        save_outputs(run_dir, {"controller_timing": self.timing, "controller_trace": self.trace,
                               "controller_torque_tx": self.torque_tx},
                     "controller_summary.json", self.summary)
