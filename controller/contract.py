"""The controller's I/O contract: what a cycle reads and writes, as values.

Each profile (the DBC profile, classic or secured CAN FD, and CiA 402) implements
``ControllerIO``; the node sees nothing else of it.  ``read(now)`` hands over what arrived
since the last read as one ``Inputs``: the newest feedback ``Sample`` (or None), the operator
commands with their verdicts in the order the supervisor takes them, the verdict of the frame
checks and whether the drives are ready.  What a sample means (fresh, how many plant
periods it spans, its latency) is decided by the I/O, once (``SampleMaker``, below).
``write(now, Outputs)`` turns the cycle's decision into frames.

Values, not shared state: the node never sets or clears an attribute of its I/O, and what
``read`` handed over is gone from the I/O.

Below the value types, the pure pieces every profile's I/O makes them with: the feedback
clock, the sample maker and the operator queue.

**The feedback clock** (``FeedbackClock``): how many plant periods passed between two
feedback samples, from their arrival times.

The alive counter counts frames *sent*, not time: a real-time plant that stalls integrates
the periods it missed with the held torque and then sends its next frame one counter step
later, several periods of plant time later.  Told "one period", the velocity observer
predicts 1 ms of motion, sees the rest as a residual (a jump in velocity and bias) and the
reference advances 1 ms while the arm moved 9: a torque kick that rings for 0.2 s.

The arrival times (the kernel's receive stamps) keep the plant's tick grid: a frame goes out
within a substep of its tick (a plant later than that skips the tick instead).  So the tick
index of a frame is round((arrival - phase) / period), with ``phase`` the grid's offset,
tracked slowly; jitter below half a period does not change it.  The counter stays a lower
bound (frames lost on the bus are counted by it).  Pure: no clock, the caller passes the
stamps; lockstep (no wall-time grid) does not use it.

**What a feedback frame means** (``SampleMaker``), decided once, on the I/O side: a ``Sample``.

- **Periods**: the alive counter's step since the previous sample (modulo the counter's
  range; 1 for the first), at least 1.  In real time the arrival times can say more: a plant
  that stalled sends one frame for many periods (``FeedbackClock``).  Lockstep has no
  wall-time grid: the counter alone.
- **Restart**: the first sample, and (real time) the first after the stream went stale, that
  is after more than ``stale_after`` cycles of the controller without one, count as one
  period, and the arrival grid starts afresh at them.  Cycles are those the controller ran
  (``read`` is called once per cycle), so a stall of the host that froze both nodes is no
  silence of the plant.
- **Gap**: whole periods between two arrivals (how much plant time a lagging frame stands for).
- **Latency**: the arrival time and the fixed command latency; the sample says how old it
  is at any instant (``Sample.latency``); none in lockstep.

**Operator commands** (``OperatorQueue``, ``OperatorCommands``) as both controller hardware
interfaces (DBC and CiA 402) take them: judged by the node's OperatorGate, then handed to the
supervisor once per cycle.

Stopping never waits for queue space: ESTOP and DISABLE are not queued but latched
(``OperatorQueue.stop``, the strongest of the cycle), so a burst of other commands, however
long, cannot push a stop out; the supervisor gets it in the cycle it arrived.  The other
commands go to a fixed ring of MAX_EVENTS; when it is full the OLDEST is displaced (counted,
``displaced``: the newest commands are the operator's current intent) and never a stop.

**The contract's cycle** (``CyclicIO``), written once for both profiles' I/O.

A profile class brings the frame-level pieces (``drain``, ``read_one``, ``write_torque``,
``write_challenge``, ``write_status``, ``start``, ``discard_backlog``, ``frames_summary``)
and the state they fill (``feedback``/``fresh``, ``operator``, ``verdict``, ``ready``); this
mixin turns them into values: ``read`` and ``poll`` hand over an ``Inputs`` and forget
what they handed over, ``write`` takes an ``Outputs``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

from controller.config import ControllerConfig
from uwarm_common.protocol import FaultReason, OpCommand, Refusal
from uwarm_common.secoc import OperatorGate
from uwarm_common.streams import ControllerStatus, JointFeedback, OperatorEvent


class Sample(NamedTuple):
    """One feedback sample, as the I/O judged it."""

    counter: int  # the frame's alive counter (DBC) or the SYNC it answered (CiA 402)
    counts1: float  # joint angles [encoder counts]
    counts2: float
    periods: int  # plant periods since the previous sample (>= 1; 1 after a restart)
    gap: int  # whole periods between this sample's arrival and the previous one's
    arrival_ns: int  # when it arrived (CLOCK_MONOTONIC; kernel stamp where there is one)
    command_latency_s: float  # the fixed part of its latency (drive, bus); 0 in lockstep
    timed: bool  # real time: its arrival time means wall time (lockstep: it does not)
    restarted: bool  # the first sample, or the first after the stream went stale
    watchdog: bool  # the plant's drive watchdog tripped
    fault: bool  # the plant (or a drive) is in fault
    lagging: bool  # the emulator stalled before this frame and did not simulate it

    def latency(self, now: int) -> float:
        """How long after its sample instant a torque computed at ``now`` acts [s]."""
        if not self.timed:
            return 0.0
        return (now - self.arrival_ns) * 1e-9 + self.command_latency_s


class Command(NamedTuple):
    """An operator command; ``refusal`` != 0: the I/O refused it (authentication)."""

    command: int
    law: int
    refusal: int


class Inputs(NamedTuple):
    sample: Sample | None  # the newest feedback since the last read; None: none came
    commands: tuple[Command, ...]  # stops in their place, never displaced by a queue
    verdict: FaultReason  # a frame check that must fault the controller (NONE: none)
    ready: bool  # the drives can be enabled (the DBC plant always can)
    rejected: int  # frames rejected since the last read


class Outputs(NamedTuple):
    tau1: float  # [N m]; 0 unless enabled
    tau2: float
    enable: bool
    stop: bool  # FAULT/ESTOP: stop the drives (CiA 402: quick stop; DBC: enable off)
    status: ControllerStatus | None  # the status frames to send this cycle, if any
    refusal: int  # the supervisor's last refusal (protocol.Refusal), for the verdict frames


NO_COMMANDS: tuple[Command, ...] = ()


class ControllerIO(Protocol):
    """One profile's I/O (ros2_control's hardware interface, for one role)."""

    counts_per_rev: int  # final once ``configure`` returned
    phase_lockable: bool  # the plant sends on its own clock: the wake can lock to it

    def configure(self, keep_alive: Callable[[], bool]) -> None:
        """Bring-up before the first cycle (CiA 402: boot, SDO set-up, NMT start); calls
        ``keep_alive`` while it waits (False: give up).  Raises DriveSetupError."""

    def activate(self) -> None:
        """Right before the first real-time cycle: what queued during set-up is dropped."""

    def read(self, now: int) -> Inputs:
        """Everything that arrived since the last read (real time, once per cycle)."""

    def poll(self, timeout: float) -> Inputs:
        """Lockstep: at most one frame, waiting up to ``timeout``; a cycle is due when the
        returned Inputs carry a sample."""

    def write(self, now: int, out: Outputs) -> None:
        """The cycle's torque frame(s), and the status frames when ``out.status`` is set."""

    def publish(self, status: ControllerStatus, refusal: int) -> None:
        """The status frames alone (before the first cycle, idle, after the last)."""

    def rehearse(self) -> None:
        """In the spin tail before a deadline: the hot path once, nothing sent, taken or
        changed (warms the caches)."""

    def idle(self, now: int) -> int:
        """Off the critical path, after a real-time cycle: drain echoes and status traffic
        (a feedback frame read here is the next read's sample); returns frames rejected."""

    def deactivate(self) -> None:
        """Zero torque with enable off, sent more than once (a lost frame must not leave
        the drives on)."""

    def close(self) -> None:
        """Leave the bus in a safe state (CiA 402: quick stop, disable, pre-operational)."""

    def summary(self) -> dict[str, Any]:
        """``profile``, ``secured_fd``, ``frames`` (counts) and ``clock_corrected``."""


PHASE_GAIN = 1.0 / 64.0  # the grid offset's tracking gain per frame


class FeedbackClock:
    def __init__(self, period_ns: int) -> None:
        if period_ns <= 0:
            raise ValueError("period_ns must be > 0")
        self.period_ns = period_ns
        self.phase_ns = 0.0  # arrival time of tick 0 on the grid
        self.tick = 0  # grid index of the last sample
        self.started = False
        self.corrected = 0  # samples where the arrival time said more than the counter

    def reset(self) -> None:
        self.started = False
        self.tick = 0

    def periods(self, counter_steps: int, arrival_ns: int, lagging: bool = False) -> int:
        """Plant periods since the previous sample: the counter's step, or more when the
        arrival time lies whole periods beyond what the counter says.  ``lagging``: the
        emulator says it stalled and did not simulate that wall time (its lagging flag): the
        counter's step it is, and the grid moves on by the whole periods it lost."""
        if not self.started:
            self.started = True
            self.phase_ns = float(arrival_ns)
            self.tick = 0
            return counter_steps
        t = self.period_ns
        offset = arrival_ns - self.phase_ns
        # round half up without float floor: ticks since the grid's origin
        grid_steps = int((offset + 0.5 * t) // t) - self.tick
        steps = counter_steps
        if lagging:
            if grid_steps > counter_steps:
                self.phase_ns += (grid_steps - counter_steps) * t
        elif grid_steps > counter_steps:
            steps = grid_steps
            self.corrected += 1
        self.tick += steps
        residual = arrival_ns - (self.phase_ns + self.tick * t)
        if -0.5 * t < residual < 0.5 * t:
            self.phase_ns += PHASE_GAIN * residual
        return steps


@dataclass(frozen=True)
class Sampling:
    """How the I/O judges samples: given to every profile's I/O, never defaulted there."""

    period_ns: int = 1_000_000
    lockstep: bool = False
    stale_after: int = 3  # cycles without a sample after which the stream restarts
    command_latency_us: float = 0.0

    @classmethod
    def of(cls, cfg: ControllerConfig) -> Sampling:
        return cls(round(1e9 / cfg.rate_hz), cfg.lockstep, cfg.feedback_timeout_periods,
                   cfg.command_latency_us)


class SampleMaker:
    def __init__(self, sampling: Sampling, counter_modulus: int) -> None:
        self.period_ns = sampling.period_ns
        self.counter_modulus = counter_modulus
        self.lockstep = lockstep = sampling.lockstep
        self.stale_after = sampling.stale_after
        self.command_latency_s = 0.0 if lockstep else sampling.command_latency_us * 1e-6
        self.clock = FeedbackClock(self.period_ns)
        self.previous = -1  # counter of the previous sample; -1: the stream (re)starts
        self.previous_arrival = 0
        self.silent = 0  # reads since the last sample

    def nothing(self) -> None:
        """A controller cycle without a sample."""
        self.silent += 1
        if not self.lockstep and self.silent > self.stale_after:
            self.restart()  # stale

    def restart(self) -> None:
        """The next sample restarts the stream: one period, the arrival grid afresh."""
        self.previous = -1

    def sample(self, fb: JointFeedback) -> Sample:
        self.silent = 0
        arrival = fb.arrival_ns
        restarted = self.previous < 0
        if restarted:
            steps = 1
            self.clock.reset()
        else:
            steps = (fb.counter - self.previous) % self.counter_modulus
        self.previous = fb.counter
        if not self.lockstep:  # a plant that stalled sent one frame for many periods
            steps = self.clock.periods(max(1, steps), arrival, fb.lagging)
        gap = round((arrival - self.previous_arrival) / self.period_ns) \
            if self.previous_arrival else 1
        self.previous_arrival = arrival
        return Sample(fb.counter, fb.counts1, fb.counts2, max(1, steps), gap, arrival,
                      self.command_latency_s, not self.lockstep, restarted,
                      fb.watchdog_tripped, fb.plant_fault, fb.lagging)


MAX_EVENTS = 8  # non-stop operator commands kept per cycle; beyond, the oldest is displaced

# how strongly each stop command stops: the strongest of a cycle is the one applied
STOP_STRENGTH = {int(OpCommand.DISABLE): 1, int(OpCommand.ESTOP): 2}


class CommandSink(Protocol):
    """The supervisor's side (controller.supervisor.Supervisor)."""

    def command(self, command: int, law: int, feedback_healthy: bool) -> Refusal: ...

    def refused_before(self, command: int, why: Refusal) -> None: ...


class OperatorQueue:
    """One cycle's operator commands.  ``deliver`` hands them over in arrival order, with
    the latched stop in the place of the LAST stop frame of the cycle: what came before it
    runs before it (a RESET that arrived before an ESTOP cannot undo it), and if a weaker
    stop came later (ESTOP, then DISABLE) the stronger one is applied there: a reordering
    that can only stop harder.  Preallocated; no allocation per frame."""

    __slots__ = ("slots", "head", "count", "stop", "stop_after", "displaced", "stops")

    def __init__(self, size: int = MAX_EVENTS) -> None:
        self.slots = [OperatorEvent() for _ in range(size)]
        self.head = 0  # the oldest queued command's slot
        self.count = 0
        self.stop = int(OpCommand.NONE)  # the strongest stop of this cycle, NONE if none
        self.stop_after = 0  # queued commands that arrived before the last stop frame
        self.displaced = 0  # commands pushed out by newer ones (a full queue), in total
        self.stops = 0  # stop frames taken, in total

    @property
    def pending(self) -> bool:
        return self.count > 0 or self.stop != OpCommand.NONE

    def push(self, command: int, law: int, refusal: int) -> bool:
        """A judged command; a stop is latched, never queued.  True if an older command
        was displaced to make room."""
        strength = STOP_STRENGTH.get(command, 0)
        if strength and not refusal:
            if strength >= STOP_STRENGTH.get(self.stop, 0):
                self.stop = command
            self.stop_after = self.count
            self.stops += 1
            return False
        size = len(self.slots)
        displaced = self.count == size
        if displaced:  # the oldest goes: it arrived before everything still queued
            self.head = (self.head + 1) % size
            self.count -= 1
            self.displaced += 1
            if self.stop_after > 0:
                self.stop_after -= 1
        event = self.slots[(self.head + self.count) % size]
        event.command, event.law, event.refusal = command, law, refusal
        self.count += 1
        return displaced

    def event(self, i: int) -> OperatorEvent:
        """The i-th oldest queued command."""
        return self.slots[(self.head + i) % len(self.slots)]

    def deliver(self, sink: CommandSink, feedback_healthy: bool) -> None:
        """Everything of this cycle to the supervisor, then empty."""
        deliver(self.take(), sink, feedback_healthy)

    def take(self) -> tuple[Command, ...]:
        """Everything of this cycle, in the order ``deliver`` hands it over; then empty."""
        if not self.count and self.stop == OpCommand.NONE:  # the common cycle: nothing
            return NO_COMMANDS
        stop, stop_after = self.stop, self.stop_after
        out: list[Command] = []
        for i in range(self.count):
            if i == stop_after and stop:
                out.append(Command(stop, 0, 0))
            ev = self.event(i)
            out.append(Command(ev.command, ev.law, ev.refusal))
        if stop and stop_after >= self.count:
            out.append(Command(stop, 0, 0))
        self.clear()
        return tuple(out)

    def clear(self) -> None:
        self.head = self.count = self.stop_after = 0
        self.stop = int(OpCommand.NONE)


def deliver(commands: tuple[Command, ...], sink: CommandSink, feedback_healthy: bool) -> None:
    """Commands in the order ``OperatorQueue.take`` made; those the I/O refused are kept,
    counted and published as refused."""
    for c in commands:
        if c.refusal:
            sink.refused_before(c.command, Refusal(c.refusal))
        else:
            sink.command(c.command, c.law, feedback_healthy)


class OperatorCommands:
    """Mixin: the hardware class sets these attributes in its constructor."""

    gate: OperatorGate
    clock: Callable[[], int]
    operator: OperatorQueue

    def _operator(self, data: bytes | bytearray) -> int:
        """One OPERATOR_COMMAND frame; returns how many frames were rejected (0 or 1): one
        that failed its E2E check or found the MAC budget spent (the gate counts both).  An
        accepted frame that displaces an older command is counted in ``operator.displaced``
        (it was accepted, and is not counted twice)."""
        verdict = self.gate.judge(data, self.clock())
        if verdict is None:
            return 1
        if verdict.for_us:  # else an authenticated command for the plant (its drives)
            self.operator.push(int(verdict.command), verdict.law, int(verdict.refusal))
        return 0


RESYNC_EVERY = 1000  # idle calls between two re-measures of the wall/monotonic offset
_NO_FAULT = FaultReason.NONE  # a module name: an enum member's lookup costs ~0.5 us here


class CyclicIO:
    """Mixin: the profile class sets these attributes in its constructor."""

    port: Any  # the profile's uwarm_common.port.BusPort (``idle``: its clock offset)
    feedback: JointFeedback
    fresh: bool  # a feedback sample completed since the last read
    operator: OperatorQueue
    verdict: FaultReason
    ready: bool
    fault_stop: bool  # the last Outputs said stop (CiA 402: quick stop instead of enable off)
    sampler: SampleMaker
    lockstep: bool

    # ------------------------------------------------------------------ frame level
    # (the profile's own; each raises here so that a missing one is no silent no-op)
    def drain(self, now: int) -> int:
        raise NotImplementedError

    def read_one(self, timeout: float) -> bool:
        raise NotImplementedError

    def write_torque(self, tau1: float, tau2: float, enable: bool) -> None:
        raise NotImplementedError

    def write_challenge(self, refusal: int) -> None:
        raise NotImplementedError

    def write_status(self, st: ControllerStatus, refusal: int) -> None:
        raise NotImplementedError

    def start(self, keep_alive: Callable[[], bool]) -> None:
        raise NotImplementedError

    def discard_backlog(self) -> None:
        raise NotImplementedError

    def rehearse(self) -> None:
        """Warm the I/O's hot path before a deadline, changing nothing (default: nothing)."""

    def frames_summary(self) -> dict[str, Any]:
        raise NotImplementedError

    # ------------------------------------------------------------------ the contract
    def configure(self, keep_alive: Callable[[], bool]) -> None:
        self.start(keep_alive)

    def activate(self) -> None:
        self.discard_backlog()

    def read(self, now: int) -> Inputs:
        return self._take(self.drain(now), True)

    def poll(self, timeout: float) -> Inputs:
        self.fresh = False
        self.read_one(timeout)
        return self._take(0, False)

    def _take(self, rejected: int, counted: bool) -> Inputs:
        """What arrived, as values; the I/O keeps nothing of it for the next cycle."""
        sample = None
        if self.fresh:
            self.fresh = False
            sample = self.sampler.sample(self.feedback)
        elif counted:
            self.sampler.nothing()
        verdict, self.verdict = self.verdict, _NO_FAULT
        return Inputs(sample, self.operator.take(), verdict, self.ready, rejected)

    def write(self, now: int, out: Outputs) -> None:
        self.fault_stop = out.stop
        if self.lockstep:
            # the plant steps only on our answer: if a storm made it lose our epoch it must
            # get it back at once, not at the next status period
            self.write_challenge(out.refusal)
        self.write_torque(out.tau1, out.tau2, out.enable)
        if out.status is not None:
            if self.lockstep:
                self.write_status(out.status, out.refusal)
            else:
                # real time: sent by ``idle`` right after the cycle (the runner's ``after``),
                # off its critical path: the deadline is for the torque frame, and the five
                # status frames took ~130 us of every tenth cycle
                self._pending_status = (out.status, out.refusal)

    def publish(self, status: ControllerStatus, refusal: int) -> None:
        self._flush_status()  # in order: a cycle's status not yet sent goes first
        self.write_status(status, refusal)

    def idle(self, now: int) -> int:
        self._flush_status()
        rejected = self.drain(now)
        if self._idles % RESYNC_EVERY == 0:
            self.port.resync_clock()
        self._idles += 1
        return rejected

    _idles = 0
    _pending_status: tuple[ControllerStatus, int] | None = None

    def _flush_status(self) -> None:
        pending = self._pending_status
        if pending is not None:
            self._pending_status = None
            self.write_status(*pending)

    def deactivate(self) -> None:
        self._flush_status()  # a cycle's status not yet sent goes before the zero torques
        for _ in range(3):  # a lost frame must not leave the drives on
            self.write_torque(0.0, 0.0, False)

    def summary(self) -> dict[str, Any]:
        frames = self.frames_summary()
        return {"profile": frames.get("profile", "dbc"),
                "secured_fd": bool(getattr(self, "secured", False)),
                "frames": frames, "clock_corrected": self.sampler.clock.corrected}
