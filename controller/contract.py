"""The controller's I/O contract: what a cycle reads and writes, as values.

Each profile (the DBC profile, classic or secured CAN FD, and CiA 402) implements
``ControllerIO``; the node sees nothing else of it.  ``read(now)`` hands over what arrived
since the last read as one ``Inputs``: the newest feedback ``Sample`` (or None), the operator
commands with their verdicts in the order the supervisor takes them, the verdict of the frame
checks and whether the drives are ready.  What a sample means (fresh, how many plant
periods it spans, its latency) is decided by the I/O, once (``controller.sampling``).
``write(now, Outputs)`` turns the cycle's decision into frames.

Values, not shared state: the node never sets or clears an attribute of its I/O, and what
``read`` handed over is gone from the I/O.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

from uwarm_common.frames import ControllerStatus
from uwarm_common.protocol import FaultReason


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
