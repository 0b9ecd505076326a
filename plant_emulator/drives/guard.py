"""What a servo drive does on its own: the command watchdog and the e-stop latch.

Torque is applied only while valid commands keep arriving (within ``watchdog_ns`` of each
other) and no e-stop is latched.  Until the first valid command the guard holds zero torque
(a drive never moves before it is commanded); that start-up state is not a trip, and the
first valid stream starts it.

A trip after that *latches*: a controller that died (or was stopped) cannot be revived, nor
impersonated, by whoever sends the next valid frame.  Torque stays zero until the operator's
RESET (authenticated where a key is configured) and then a fresh ENABLE: the stream's enable
bit seen 0 after the RESET, then 1.

The silence the watchdog measures is the controller's, not ours: time in which the plant
itself did not run (its wake came late: the host stalled, or it was SIGSTOPped; the node
reports it through ``stalled``) is not counted, so frames that queued meanwhile and arrive
on resume find the guard untripped.  An e-stop is released only by RESET.
"""

from __future__ import annotations


class DriveGuard:
    def __init__(self, watchdog_ns: int, torque_range: tuple[float, float]) -> None:
        self.watchdog_ns = watchdog_ns
        self.lo, self.hi = torque_range
        self.tripped = True  # zero torque: before the first valid frame, or latched
        self.latched = False  # tripped after having been commanded: RESET + fresh ENABLE
        self.trips = 0
        self.estopped = False
        self.enable = False
        self.last_valid_ns = 0
        self.stalled_ns = 0  # our own stall since the last valid frame (not its silence)
        self.tau = [0.0, 0.0]
        self.latched_ns = 0  # total time latched, up to the last release
        self._latched_at = 0
        self._reset_seen = False  # a RESET arrived while latched
        self._disable_seen = False  # ... and then a frame with enable 0

    def command(self, tau1: float, tau2: float, enable: bool, now: int) -> bool:
        """A valid torque frame; returns True if it started the torque (the first frame
        after start, or the fresh ENABLE that released a latched trip)."""
        self.last_valid_ns = now
        self.stalled_ns = 0
        first = False
        if self.latched:
            if not self._release(enable, now):
                return False
            first = True
        elif self.tripped:
            self.tripped = False
            first = True
        if not self.estopped:
            self.enable = enable
            lo, hi = self.lo, self.hi  # a raw field can exceed the DBC range: clamp
            self.tau[0] = min(max(tau1, lo), hi) if enable else 0.0
            self.tau[1] = min(max(tau2, lo), hi) if enable else 0.0
        return first

    def _release(self, enable: bool, now: int) -> bool:
        """While latched: after a RESET, enable 0 then 1 releases the trip."""
        if not self._reset_seen:
            return False
        if not enable:
            self._disable_seen = True
            return False
        if not self._disable_seen:
            return False  # the enable bit never dropped since the RESET: not fresh
        self.latched = self.tripped = False
        self._reset_seen = self._disable_seen = False
        self.latched_ns += now - self._latched_at
        return True

    def stalled(self, ns: int) -> None:
        """The plant itself did not run for ``ns`` (its deadlines passed): not silence of
        the controller's."""
        self.stalled_ns += ns

    def estop(self) -> None:
        self.estopped = True
        self.tau[0] = self.tau[1] = 0.0

    def reset(self) -> None:
        """The operator's RESET: releases an e-stop; a latched trip waits for a fresh
        ENABLE in the stream after it."""
        self.estopped = False
        if self.latched:
            self._reset_seen = True
            self._disable_seen = False

    def check(self, now: int) -> None:
        """Once per substep: trip on silence, and hold zero torque while tripped/stopped."""
        if not self.tripped and now - self.last_valid_ns - self.stalled_ns > self.watchdog_ns:
            self.tripped = self.latched = True
            self.trips += 1
            self._latched_at = now
            self._reset_seen = self._disable_seen = False
            self.enable = False
        if self.tripped or self.estopped:
            self.tau[0] = self.tau[1] = 0.0

    def latched_time_ns(self, now: int) -> int:
        """Time spent latched so far (including a latch still holding at ``now``)."""
        return self.latched_ns + (now - self._latched_at if self.latched else 0)
