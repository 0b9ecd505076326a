"""The controller's lifecycle: INIT -> READY -> ACTIVE <-> FAULT / ESTOP, as a pure machine.

Inputs each cycle: whether feedback has been seen and is healthy (fresh enough), the plant's
watchdog and fault bits, verdicts from the frame checks (a CRC-error run, a counter jump,
a non-finite value) and operator commands.  Outputs: the state, the latched fault reason and,
for every command that is not carried out, a refusal reason (kept, counted, logged and put
on the bus), never a silent drop.

| from          | input                                        | to     |
|---------------|----------------------------------------------|--------|
| INIT          | first healthy feedback                       | READY  |
| READY         | ENABLE (feedback healthy) / auto-enable once | ACTIVE |
| ACTIVE        | DISABLE                                      | READY  |
| ACTIVE, READY | fault verdict                                | FAULT  |
| ACTIVE        | feedback stale / plant fault bit             | FAULT  |
| ACTIVE        | plant watchdog tripped after it was clear,   | FAULT  |
|               | or still tripped ARM_CYCLES after ENABLE     |        |
| FAULT         | ENABLE (feedback healthy)                    | ACTIVE |
| FAULT, ESTOP  | RESET                                        | READY  |
| any           | ESTOP                                        | ESTOP  |

Refusal reasons are the DBC's (protocol.Refusal); the hardware interface adds the
authentication ones (NOT_AUTHENTICATED, BAD_MAC, STALE_NONCE) before a command gets here.

``step(now, Inputs, stalled) -> Decision`` is one cycle: our own stall, the I/O's verdict,
the operator commands, the feedback rules (silence counted in cycles this controller ran,
the plant's lag, watchdog and fault bits) and the lifecycle, in that order; the Decision
says what the owner must do (start the law afresh, load another law) and whether the
feedback is healthy.  Nothing is left for the owner to clear or to count.  ``between``
takes what came between two lockstep cycles: the verdict, the commands, and how long the
node waited for the plant (summed here: the lockstep FEEDBACK_STALE rule).  The law's own
verdicts (non-finite, motion guards) come after the law: ``law_stepped``.

Below the supervisor, the controller's own safety accounting it decides on, pure: no clock,
no I/O, fixed-size state.

Three questions kept apart (issue 21):

- **Did I run?**  ``StallLog``: every gap between two of the controller's own wakes longer
  than two periods is a stall of ours (a loaded host, SIGSTOP, a VM pause), with its length
  and time.  Beyond ``limit_ns`` it is the controller's own fault (OVERRUN): a controller that
  did not run that long does not pick up as if nothing happened.
- **Was the plant silent while I ran?**  Counted in cycles the controller executed (the
  supervisor's ``silent``), not wall time: a host stall freezes both nodes and is no silence
  of the plant.
- **Does the motion stay sane?**  ``MotionGuard``: the tracking error and the time a torque
  sits at its limit, whatever the host does; ``LagMeter``: how much plant time the emulator
  says it could not simulate.

``ResumeRamp``: after a gap the law restarts from what it measures now (the node re-seeds the
core) and its torque is ramped from zero, so no command computed across the gap reaches the
arm as a step.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from controller.contract import Inputs, deliver
from uwarm_common.protocol import FaultReason, OpCommand, Refusal, State

# after ENABLE, the plant's watchdog bit must clear within this many cycles (its first
# frames may predate our first enabled torque); a plant that stays tripped is a fault
ARM_CYCLES = 50
# The events log keeps every state change (up to this many) whatever else happens: a
# refusal flood has its own, smaller share of the log and is counted beyond it.
STATE_EVENTS_KEPT = 1000
REFUSAL_EVENTS_KEPT = 100
# Lockstep: the plant is gone after this long spent waiting for its feedback (time the node
# really waited, not wall time: a stalled machine freezes both nodes alike).
LOCKSTEP_FEEDBACK_TIMEOUT_NS = 5_000_000_000
# module names for the per-cycle checks: an enum member's lookup costs ~1 us here
_INIT, _READY, _ACTIVE = State.INIT, State.READY, State.ACTIVE
_NO_FAULT = FaultReason.NONE


class Decision(NamedTuple):
    activated: bool  # entered ACTIVE since the last step: the law and reference start afresh
    law: int | None  # the law selected since the last decision (None: unchanged)
    healthy: bool  # feedback seen and, in real time, not silent beyond the limit


CARRY_ON = Decision(False, None, True)
CARRY_ON_STALE = Decision(False, None, False)


class EventLog:
    """State changes and refusals, in order; each kind has its share, beyond it counted."""

    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []
        self.kept = {"state": 0, "refusal": 0}
        self.not_logged = {"state": 0, "refusal": 0}

    def add(self, kind: str, row: dict[str, Any]) -> None:
        if self.kept[kind] >= (REFUSAL_EVENTS_KEPT if kind == "refusal" else STATE_EVENTS_KEPT):
            self.not_logged[kind] += 1
        else:
            self.kept[kind] += 1
            self.events.append(row)


class Supervisor:
    def __init__(self, enable_on_start: bool = False, known_laws: frozenset[int] = frozenset(),
                 law: int = 0, *, realtime: bool = False, stale_after: int = 0,
                 lag: LagMeter | None = None,
                 lockstep_timeout_ns: int = LOCKSTEP_FEEDBACK_TIMEOUT_NS) -> None:
        """``realtime``: silence beyond ``stale_after`` cycles and a plant that lags beyond
        ``lag``'s limit are faults (lockstep: the plant's time waits for us; neither is,
        but a wait for feedback beyond ``lockstep_timeout_ns`` while ACTIVE is)."""
        self.state = State.INIT
        self.fault = FaultReason.NONE
        self.law = law
        self.known_laws = known_laws
        self.enable_on_start = enable_on_start
        self.trajectory_running = True
        self.last_refusal = Refusal.NONE
        self.refusals = [0] * len(Refusal)
        self.realtime = realtime
        self.stale_after = stale_after
        self.lag = lag
        self.lockstep_timeout_ns = lockstep_timeout_ns
        self.seen = False  # a feedback sample came since the start
        self.silent = 0  # cycles this controller ran since the last sample
        self._plant_bits = (False, False)  # the newest sample's watchdog and fault bits
        self._entered = False  # entered ACTIVE since the last step
        self._selected: int | None = None  # law selected since the last decision
        self.log = EventLog()
        self.events, self.events_not_logged = self.log.events, self.log.not_logged
        self.now = 0  # the time stamp of this step's events
        self.waited_ns = 0  # lockstep: time the node waited for feedback since the last
        self._auto_enabled = False
        self._plant_armed = False  # the plant's watchdog was seen clear since activation
        self._tripped_cycles = 0  # cycles ACTIVE with the plant's watchdog never clear

    # ------------------------------------------------------------------ transitions
    def _event(self, what: str, kind: str = "state") -> None:
        self.log.add(kind, {"t_ns": self.now, "event": what, "state": self.state.name,
                            "fault": self.fault.name})

    def _set(self, state: State) -> None:
        if state != self.state:
            self.state = state
            self._event(f"state -> {state.name}")

    def _activate(self) -> None:
        self.fault = FaultReason.NONE
        self._plant_armed = False
        self._tripped_cycles = 0
        self._entered = True
        self._set(State.ACTIVE)

    def _refuse(self, command: int, why: Refusal) -> Refusal:
        self.last_refusal = why
        self.refusals[why] += 1
        name = OpCommand(command).name if command in OpCommand._value2member_map_ else command
        self._event(f"refused {name}: {why.name}", "refusal")
        return why

    def refused_before(self, command: int, why: Refusal) -> None:
        """A command the hardware interface already refused (authentication): kept, counted
        and published like the supervisor's own refusals."""
        self._refuse(command, why)

    # ------------------------------------------------------------------ one cycle
    @property
    def feedback_healthy(self) -> bool:
        """Feedback seen, and (real time) not missing for more cycles than the limit: cycles
        this node ran, so a stall of ours (the host froze us both) is no plant silence."""
        return self.seen and (not self.realtime or self.silent <= self.stale_after)

    def step(self, now: int, inputs: Inputs, stalled: bool = False) -> Decision:
        """One cycle, before the law; ``stalled``: this controller did not run beyond its
        stall limit before this cycle (no pick-up as if nothing happened)."""
        self.now = now  # every event of this cycle (observe's transitions too) carries it
        if stalled and self.state == State.ACTIVE:
            self.fault_verdict(FaultReason.OVERRUN)
        fb = inputs.sample
        if fb is not None:
            self.seen = True
            self.waited_ns = 0
            self._plant_bits = (fb.watchdog, fb.fault)
        if inputs.commands or inputs.verdict != _NO_FAULT:
            self._take(inputs)  # judged on the feedback as it was before this sample
        if fb is not None:
            self.silent = 0
            if self.lag is not None and self.lag.sample(fb.lagging, fb.gap) \
                    and self.state == _ACTIVE and self.realtime:
                self.fault_verdict(FaultReason.PLANT_LAGGING)
        else:
            self.silent += 1
        healthy = self.feedback_healthy
        self.observe(fb is not None and inputs.ready, healthy, *self._plant_bits)
        if not self._entered and self._selected is None:  # the common cycle: no allocation
            return CARRY_ON if healthy else CARRY_ON_STALE
        decision = Decision(self._entered, self._selected, healthy)
        self._entered, self._selected = False, None
        return decision

    def between(self, now: int, inputs: Inputs, waited_ns: int) -> Decision:
        """Lockstep, between two cycles: the verdict and the commands that came, and
        ``waited_ns`` more spent waiting for the plant's feedback (beyond
        ``lockstep_timeout_ns`` in all since the last sample: it is gone).  An
        activation is reported by the next ``step``."""
        self.now = now
        self._take(inputs)
        self.waited_ns += waited_ns
        if self.state == State.ACTIVE and self.waited_ns > self.lockstep_timeout_ns:
            self.fault_verdict(FaultReason.FEEDBACK_STALE)
        if self._selected is None:
            return CARRY_ON if self.feedback_healthy else CARRY_ON_STALE
        decision = Decision(False, self._selected, self.feedback_healthy)
        self._selected = None
        return decision

    def law_stepped(self, non_finite: bool, motion: FaultReason) -> None:
        """After the law: a non-finite value in it, or a motion guard's verdict (tracking
        error, saturation: controller.supervisor.MotionGuard), faults."""
        if non_finite:
            self.fault_verdict(FaultReason.NON_FINITE)
        if motion != _NO_FAULT:
            self.fault_verdict(motion)

    def _take(self, inputs: Inputs) -> None:
        """Verdicts and operator commands, in the order they matter."""
        if inputs.verdict != FaultReason.NONE:
            self.fault_verdict(inputs.verdict)
        if inputs.commands:  # stops in their place, never displaced by a queue
            deliver(inputs.commands, self, self.feedback_healthy)

    # ------------------------------------------------------------------ rules
    def fault_verdict(self, reason: FaultReason) -> None:
        """A frame check failed (CRC run, counter jump, non-finite): latch a fault."""
        if self.state in (State.ACTIVE, State.READY):
            self.fault = reason
            self._set(State.FAULT)

    def observe(self, feedback_seen: bool, feedback_healthy: bool, plant_watchdog: bool,
                plant_fault: bool) -> None:
        """Once per cycle, before the law."""
        if self.state == _INIT and feedback_seen:
            self._set(State.READY)
        if (self.state == _READY and self.enable_on_start and not self._auto_enabled
                and feedback_seen and not plant_watchdog):
            self._auto_enabled = True
            self._activate()
        if self.state == _ACTIVE:
            if feedback_seen and not plant_watchdog:
                self._plant_armed = True
            elif plant_watchdog and not self._plant_armed:
                self._tripped_cycles += 1
            if plant_fault:
                self.fault_verdict(FaultReason.PLANT_FAULT)
            elif plant_watchdog and (self._plant_armed or self._tripped_cycles > ARM_CYCLES):
                # the drives zeroed the torque on their own (they missed our frames, or stay
                # latched): we do not carry on as if they applied it
                self.fault_verdict(FaultReason.PLANT_WATCHDOG)
            elif not feedback_healthy:
                self.fault_verdict(FaultReason.FEEDBACK_STALE)

    def command(self, command: int, law: int, feedback_healthy: bool) -> Refusal:
        """An operator command; returns why it was not carried out (NONE: it was)."""
        if command == OpCommand.ESTOP:
            self._set(State.ESTOP)
        elif command == OpCommand.RESET:
            if self.state not in (State.FAULT, State.ESTOP):
                return self._refuse(command, Refusal.STATE_FORBIDS)
            self.fault = FaultReason.NONE
            self._set(State.READY)
        elif command == OpCommand.ENABLE:
            if self.state not in (State.READY, State.FAULT):
                return self._refuse(command, Refusal.STATE_FORBIDS)
            if not feedback_healthy:
                return self._refuse(command, Refusal.FEEDBACK_NOT_FRESH)
            self._activate()
        elif command == OpCommand.DISABLE:
            if self.state == State.ACTIVE:
                self._set(State.READY)
        elif command == OpCommand.SELECT_LAW:
            if law not in self.known_laws:
                return self._refuse(command, Refusal.UNKNOWN_LAW)
            if self.state == State.ACTIVE:  # never switch mid-motion
                return self._refuse(command, Refusal.LAW_WHILE_ACTIVE)
            self.law = law
            self._selected = law
            self._event(f"law -> {law}")
        elif command == OpCommand.START_TRAJECTORY:
            self.trajectory_running = True
        elif command == OpCommand.STOP_TRAJECTORY:
            self.trajectory_running = False
        else:
            return self._refuse(command, Refusal.UNKNOWN_COMMAND)
        self.last_refusal = Refusal.NONE
        return Refusal.NONE

    def shutdown(self, now: int) -> None:
        """The process is stopping: drives off."""
        self.now = now
        if self.state == State.ACTIVE:
            self._set(State.READY)
            self._event("shutdown")


STALL_EVENTS = 32  # the longest stalls kept for the summary (fixed size)


class StallLog:
    """The controller's own stalls: count, total, and the longest ``STALL_EVENTS``."""

    def __init__(self, period_ns: int, limit_ns: int) -> None:
        self.period_ns = period_ns
        self.limit_ns = limit_ns  # 0: no limit
        self.count = 0
        self.total_ns = 0
        self.over_limit = 0
        self._gap = [0] * STALL_EVENTS  # stall length [ns], sorted longest first
        self._at = [0] * STALL_EVENTS  # wake time that ended it [ns]

    def wake(self, prev_wake_ns: int, wake_ns: int) -> int:
        """Between two wakes; returns the stall [ns] (0: none).  The stall is what exceeds
        one period."""
        if prev_wake_ns <= 0:
            return 0
        gap = wake_ns - prev_wake_ns - self.period_ns
        if gap < self.period_ns:  # within one missed period: jitter, counted by the runner
            return 0
        self.count += 1
        self.total_ns += gap
        if self.limit_ns and gap > self.limit_ns:
            self.over_limit += 1
        if gap > self._gap[-1]:
            i = STALL_EVENTS - 1
            while i > 0 and self._gap[i - 1] < gap:
                self._gap[i], self._at[i] = self._gap[i - 1], self._at[i - 1]
                i -= 1
            self._gap[i], self._at[i] = gap, wake_ns
        return gap

    def exceeds_limit(self, gap_ns: int) -> bool:
        return bool(self.limit_ns) and gap_ns > self.limit_ns

    def longest(self, origin_ns: int = 0) -> list[dict[str, float]]:
        """The longest stalls, ``at_s`` relative to ``origin_ns``."""
        return [{"ms": round(g * 1e-6, 3), "at_s": round((a - origin_ns) * 1e-9, 3)}
                for g, a in zip(self._gap, self._at, strict=True) if g]

    def summary(self, origin_ns: int = 0) -> dict[str, object]:
        return {"count": self.count, "total_ms": round(self.total_ns * 1e-6, 3),
                "limit_ms": self.limit_ns * 1e-6, "over_limit": self.over_limit,
                "longest": self.longest(origin_ns)[:10]}


class MotionGuard:
    """Never diverge: while ACTIVE the tracking error stays within ``max_error_rad`` and no
    torque is held at its limit for more than ``max_saturated`` consecutive law steps.

    An arm enabled away from its reference (it moved on its own before ENABLE) first has to
    get there: the guard arms when the error is first within the limit, and an arm that
    does not get there within ``max_approach`` steps is a fault too."""

    def __init__(self, max_error_rad: float, max_saturated: int,
                 tau_max: tuple[float, float], max_approach: int = 2000) -> None:
        self.max_error = max_error_rad  # 0: off
        self.max_saturated = max_saturated  # 0: off
        self.max_approach = max_approach
        self.tau_max = tau_max
        self.saturated = [0, 0]  # consecutive steps at the limit, per joint
        self.armed = False
        self.approach = 0  # steps since activation with the error still outside the limit
        self.worst_error = 0.0  # while armed
        self.worst_saturated = 0

    def reset(self) -> None:
        self.saturated[0] = self.saturated[1] = 0
        self.armed = False
        self.approach = 0

    def check(self, e1: float, e2: float, tau1: float, tau2: float) -> FaultReason:
        e = abs(e1) if abs(e1) > abs(e2) else abs(e2)
        if e1 != e1 or e2 != e2:  # NaN: never "within the limit"
            e = e1 if e1 != e1 else e2
        if not self.max_error:
            self.armed = True
        elif not self.armed:
            if e <= self.max_error:
                self.armed = True
            else:  # still approaching the reference (NaN too, until the limit)
                self.approach += 1
                return FaultReason.TRACKING_LIMIT if self.approach > self.max_approach \
                    else _NO_FAULT
        if e > self.worst_error:
            self.worst_error = e
        if self.max_error and not e <= self.max_error:  # NaN fails too
            return FaultReason.TRACKING_LIMIT
        for i, tau in ((0, tau1), (1, tau2)):
            at_limit = abs(tau) >= self.tau_max[i] * 0.999
            self.saturated[i] = self.saturated[i] + 1 if at_limit else 0
            if self.saturated[i] > self.worst_saturated:
                self.worst_saturated = self.saturated[i]
            if self.max_saturated and self.saturated[i] > self.max_saturated:
                return FaultReason.SATURATION_LIMIT
        return _NO_FAULT


class LagMeter:
    """How much plant time the emulator says it could not simulate (its lagging flag on a
    frame; the frame's arrival gap says how long): a leaky sum over about one second of
    frames, in periods; above ``limit`` periods (``limit_ms_per_s``) the run is no longer an
    experiment in real time (PLANT_LAGGING).  Time, not frames: since the emulator freezes
    at 2 ms, many short stalls are as many frames as a few long ones."""

    def __init__(self, rate_hz: float, limit_ms_per_s: float) -> None:
        self.decay = 1.0 - 1.0 / rate_hz
        self.limit = limit_ms_per_s * 1e-3 * rate_hz  # periods; 0: off
        self.score = 0.0
        self.frames = 0  # lagging frames seen in all
        self.periods = 0  # plant periods they did not simulate, in all

    def sample(self, lagging: bool, gap_periods: int = 1) -> bool:
        """One fresh feedback frame, ``gap_periods`` after the previous one; True when the
        recent not-simulated time is over the limit."""
        self.score *= self.decay
        if lagging:
            lost = max(1, gap_periods - 1)  # the frame's own period was simulated
            self.frames += 1
            self.periods += lost
            self.score += lost
        return bool(self.limit) and self.score > self.limit


class ResumeRamp:
    """After a gap longer than ``max_gap`` plant periods the law is re-seeded by the node and
    its torque ramps from 0 to 1 over ``ramp_steps`` law steps."""

    def __init__(self, max_gap: int, ramp_steps: int) -> None:
        self.max_gap = max_gap
        self.ramp_steps = max(1, ramp_steps)
        self.k = self.ramp_steps  # steps into the ramp; == ramp_steps: full torque
        self.resumes = 0

    def gap(self, periods: int) -> bool:
        """Periods since the last sample the law used; True: re-seed and ramp."""
        if periods > self.max_gap:
            self.resumes += 1
            self.k = 0
            return True
        return False

    def start(self) -> None:
        """Torque on from zero (activation)."""
        self.k = 0

    def scale(self) -> float:
        """This step's torque factor (advances the ramp)."""
        if self.k >= self.ramp_steps:
            return 1.0
        self.k += 1
        return self.k / self.ramp_steps
