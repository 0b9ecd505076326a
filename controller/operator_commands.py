"""Operator commands as both controller hardware interfaces (DBC and CiA 402) take them:
judged by the node's OperatorGate, then queued in a fixed-size list for the supervisor."""

from __future__ import annotations

from collections.abc import Callable

from uwarm_common.frames import OperatorEvent
from uwarm_common.secoc import OperatorGate

MAX_EVENTS = 8  # operator commands kept per cycle; more in one millisecond are rejected


class OperatorCommands:
    """Mixin: the hardware class sets these attributes in its constructor."""

    gate: OperatorGate
    clock: Callable[[], int]
    events: list[OperatorEvent]
    n_events: int
    events_overflow: int

    def _operator(self, data: bytes | bytearray) -> int:
        """One OPERATOR_COMMAND frame; returns how many frames were rejected (0 or 1)."""
        verdict = self.gate.judge(data, self.clock())
        if verdict is None:
            return 1
        if not verdict.for_us:
            return 0  # an authenticated command for the plant (its drives)
        if self.n_events >= MAX_EVENTS:
            self.events_overflow += 1
            return 1
        event = self.events[self.n_events]
        event.command, event.law, event.refusal = int(verdict.command), verdict.law, \
            int(verdict.refusal)
        self.n_events += 1
        return 0
