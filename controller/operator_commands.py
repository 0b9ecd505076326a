"""Operator commands as both controller hardware interfaces (DBC and CiA 402) take them:
judged by the node's OperatorGate, then handed to the supervisor once per cycle.

Stopping never waits for queue space: ESTOP and DISABLE are not queued but latched
(``OperatorQueue.stop``, the strongest of the cycle), so a burst of other commands, however
long, cannot push a stop out; the supervisor gets it in the cycle it arrived.  The other
commands go to a fixed ring of MAX_EVENTS; when it is full the OLDEST is displaced (counted,
``displaced``: the newest commands are the operator's current intent) and never a stop.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from controller.contract import NO_COMMANDS, Command
from uwarm_common.frames import OperatorEvent
from uwarm_common.protocol import OpCommand, Refusal
from uwarm_common.secoc import OperatorGate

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
