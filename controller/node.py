"""The controller process, wired: read -> decide -> step -> write -> record, once a cycle.

``read``: the I/O's ``Inputs`` (controller.contract); ``update``: ``Supervisor.step``
decides, the core steps the law on the sample; ``write``: the ``Outputs``; ``record``: the
logs (controller.records).  Parts, status frames, shutdown: controller.node_parts;
bring-up, the lockstep wait: controller.node_life.  The node sets nothing of its I/O.
"""

from __future__ import annotations

import math
from dataclasses import replace

from controller.contract import Outputs
from controller.node_life import bring_up, lockstep_wait
from controller.node_parts import NodeParts
from controller.supervisor import Decision
from uwarm_common.protocol import State
from uwarm_common.runner import CycleTimes, RunnerNode

_ACTIVE, _STOPS = State.ACTIVE, (State.FAULT, State.ESTOP)


class ControllerNode(NodeParts, RunnerNode):
    """Built by NodeParts(cfg, bus, codec, clock, sleep, run_dir, hardware, frame_key)."""

    # ------------------------------------------------------------------ the cycle
    def read(self, now: int) -> None:
        stall = self.stalls.wake(self.records.prev_wake, now)
        self.stalled = bool(stall) and self.stalls.exceeds_limit(stall)
        self.inputs = inputs = self.hw.read(now)
        if inputs.sample is not None:
            self.last_sample = inputs.sample
        self.records.rejected += inputs.rejected

    def apply(self, decision: Decision) -> None:
        """What the supervisor decided the core must do."""
        if decision.law is not None:
            self.core.set_law(replace(self.core.law_params, law=self.laws[decision.law]))
        if decision.activated:
            self.motion.reset()
            self.core.start()

    def update(self, now: int) -> None:
        sup, core, fb = self.sup, self.core, self.inputs.sample
        decision = sup.step(now, self.inputs, self.stalled)
        if decision.activated or decision.law is not None:
            self.apply(decision)
        self.stepped = False
        if sup.state == _ACTIVE and fb is not None:
            ws = core.ws
            tau = core.step(fb, True, fb.latency(now), sup.trajectory_running)
            sup.law_stepped(ws.non_finite, self.motion.check(ws.e[0], ws.e[1], tau[0], tau[1]))
            self.torque1, self.torque2 = tau[0], tau[1]
            self.stepped = True
        elif fb is not None and not self.cfg.lockstep and decision.healthy:
            # Torque off; the real-time plant's arm moves on its own until ENABLE: the
            # estimate follows it (lockstep: the plant's time waits for us, so not here)
            core.step(fb, False, fb.latency(now))
        elif not decision.healthy:
            core.lost()  # a gap: the estimate starts afresh on the next sample
        if sup.state != _ACTIVE:
            self.torque1 = self.torque2 = 0.0

    def write(self, now: int) -> None:
        state = self.sup.state
        active = state == _ACTIVE
        status = None
        if self.runner.cycles % self.status_every == 0 or state != self._published:
            status = self._status()  # a state change goes out at once, not at the next period
        self.hw.write(now, Outputs(self.torque1 if active else 0.0,
                                   self.torque2 if active else 0.0, active, state in _STOPS,
                                   status, int(self.sup.last_refusal)))

    def record(self, c: CycleTimes) -> None:
        state, cycles = int(self.sup.state), self.runner.cycles
        self.records.cycle(c, cycles, self.last_sample, self.inputs.sample, state,
                           self.core if self.stepped else None)
        if self.xcp is not None:  # the torque frame is out: DAQ samples (sent in the idle part)
            self.xcp.cycle()

    def after(self, now: int) -> None:
        fb = self.inputs.sample
        if self.phase_lock and fb is not None:
            # SYNC-consumer style PLL: move the wake so it lands `target` after arrival
            error = (self.records.prev_wake - fb.arrival_ns) - self.phase_target_ns
            self.phase_ns -= max(-20_000, min(20_000, error // 8))
        # Off the critical path: our own echoes (multicast loops them back) and status
        # traffic are drained now, so the read after the next wake sees little but the new
        # feedback.  A feedback frame arriving already is fresh for the next cycle.
        if self.xcp is not None:
            self.xcp.after()  # the DTOs sampled in ``record``, the commands (echoes: drained)
        self.records.rejected += self.hw.idle(now)

    def skipped(self, periods: int) -> None:
        pass  # counted by the runner; the law does not make up lost periods

    def finished(self) -> bool:
        if 0 <= self.max_cycles <= self.runner.cycles:
            self.stop_reason = self.stop_reason or "duration reached"
            return True
        if self.records.error:
            self.stop_reason = f"log: {self.records.error}"
            return True
        return False

    # ------------------------------------------------------------------ life
    def begin(self) -> None:
        self.send_status()  # our torque epoch before our first torque frame

    def poll(self, timeout: float) -> bool:
        """Lockstep: one frame; a cycle is due when it was fresh feedback."""
        if self.xcp is not None:
            self.xcp.idle()  # the last cycle's DTOs, after its torque frame, before the wait
        self.inputs, decision, now = lockstep_wait(self.hw, self.sup, self.clock, timeout)
        if decision is None:
            self.last_sample = self.inputs.sample
            return True
        if decision.law is not None:
            self.apply(decision)
        if self.xcp is not None:
            self.xcp.idle()
        if timeout > 0:
            self.idle_status.due(now)
        return False

    def prepare(self) -> bool:
        self.origin_ns = self.clock()
        self.setup_error = bring_up(self.hw, self._keep_alive)
        if self.setup_error:
            self.stop_reason = f"drive setup: {self.setup_error}"
            return False
        self.core.rad_per_count = math.tau / self.hw.counts_per_rev
        return True

    def start_realtime(self) -> None:
        self.hw.activate()
        self.send_status()  # our torque epoch before our first torque frame

    def finish(self) -> None:
        self.shutdown_output()

    def _keep_alive(self) -> bool:  # during bring-up: alive (in INIT); False: give up
        self.idle_status.due(self.clock())
        return self.runner.running
