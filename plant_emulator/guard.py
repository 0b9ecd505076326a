"""What a servo drive does on its own: the command watchdog and the e-stop latch.

Torque is applied only while valid commands keep arriving (within ``watchdog_ns`` of each
other) and no e-stop is latched; the watchdog starts tripped, so a drive never moves before
its first valid command.  An e-stop is released only by RESET.
"""

from __future__ import annotations


class DriveGuard:
    def __init__(self, watchdog_ns: int, torque_range: tuple[float, float]) -> None:
        self.watchdog_ns = watchdog_ns
        self.lo, self.hi = torque_range
        self.tripped = True  # until the first valid torque frame
        self.trips = 0
        self.estopped = False
        self.enable = False
        self.last_valid_ns = 0
        self.tau = [0.0, 0.0]

    def command(self, tau1: float, tau2: float, enable: bool, now: int) -> bool:
        """A valid torque frame; returns True if it was the first after a trip."""
        if not self.estopped:
            self.enable = enable
            lo, hi = self.lo, self.hi  # a raw field can exceed the DBC range: clamp
            self.tau[0] = min(max(tau1, lo), hi) if enable else 0.0
            self.tau[1] = min(max(tau2, lo), hi) if enable else 0.0
        self.last_valid_ns = now
        first = self.tripped
        self.tripped = False
        return first

    def stalled(self, ns: int) -> None:
        """The plant itself did not run for ``ns`` (its own stall, the host's): that time is
        not the controller's silence, so the watchdog does not count it."""
        self.last_valid_ns += ns

    def estop(self) -> None:
        self.estopped = True
        self.tau[0] = self.tau[1] = 0.0

    def reset(self) -> None:
        self.estopped = False

    def check(self, now: int) -> None:
        """Once per substep: trip on silence, and hold zero torque while tripped/stopped."""
        if not self.tripped and now - self.last_valid_ns > self.watchdog_ns:
            self.tripped = True
            self.trips += 1
        if self.tripped or self.estopped:
            self.tau[0] = self.tau[1] = 0.0
