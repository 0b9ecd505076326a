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
"""

from __future__ import annotations

from typing import Any, NamedTuple

from controller.contract import Inputs
from controller.operator_commands import deliver
from controller.safety import LagMeter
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
                 lag: LagMeter | None = None) -> None:
        """``realtime``: silence beyond ``stale_after`` cycles and a plant that lags beyond
        ``lag``'s limit are faults (lockstep: the plant's time waits for us; neither is)."""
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
        LOCKSTEP_FEEDBACK_TIMEOUT_NS in all since the last sample: it is gone).  An
        activation is reported by the next ``step``."""
        self.now = now
        self._take(inputs)
        self.waited_ns += waited_ns
        if self.state == State.ACTIVE and self.waited_ns > LOCKSTEP_FEEDBACK_TIMEOUT_NS:
            self.fault_verdict(FaultReason.FEEDBACK_STALE)
        if self._selected is None:
            return CARRY_ON if self.feedback_healthy else CARRY_ON_STALE
        decision = Decision(False, self._selected, self.feedback_healthy)
        self._selected = None
        return decision

    def law_stepped(self, non_finite: bool, motion: FaultReason) -> None:
        """After the law: a non-finite value in it, or a motion guard's verdict (tracking
        error, saturation: controller.safety.MotionGuard), faults."""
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
