"""Whether the emulator kept real time: the whole periods it could not simulate, when, and
the flags that say so on the bus (pure bookkeeping, fixed size).

An emulator that stalls (a loaded host, SIGSTOP, a VM pause) is not an arm that misbehaves:
it says so on its next feedback frame (the lagging flag: count it as one period) and in its
next status frame, so the controller and the launcher can tell a
starved emulator from a failing arm.
"""

from __future__ import annotations

LAG_EVENTS = 32  # the longest lags kept for the summary


class Longest:
    """The ``LAG_EVENTS`` longest events (length, wall time it ended, the arm's time then),
    longest first: fixed size, insertion in place."""

    def __init__(self) -> None:
        self.len = [0] * LAG_EVENTS
        self.wall = [0] * LAG_EVENTS
        self.sim = [0.0] * LAG_EVENTS

    def add(self, length: int, wall_ns: int, sim_t: float) -> None:
        n, w, s = self.len, self.wall, self.sim
        if length <= n[-1]:
            return
        i = LAG_EVENTS - 1
        while i > 0 and n[i - 1] < length:
            n[i], w[i], s[i] = n[i - 1], w[i - 1], s[i - 1]
            i -= 1
        n[i], w[i], s[i] = length, wall_ns, sim_t

    def rows(self, unit_ms: float, origin_ns: int) -> list[dict[str, float | None]]:
        return [{"ms": round(n * unit_ms, 3),
                 "at_s": round((w - origin_ns) * 1e-9, 3) if origin_ns else None,
                 "sim_t_s": round(s, 3)}
                for n, w, s in zip(self.len, self.wall, self.sim, strict=True) if n][:10]


class FrameGaps:
    """Feedback frames that went out a period or more late: a stall of the emulator shorter
    than ``lag_freeze_ms`` is caught up (simulated, no lagging flag), yet its frames were
    late, and at the controller's 3-period feedback timeout such a gap is a stale stream.
    Kept apart so that the launcher can name the host's stall of the plant, not the
    controller, as the cause."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self.count = 0  # gaps of two periods or more between consecutive feedback frames
        self.last_ns = 0
        self.longest = Longest()  # in µs

    def sent(self, now: int, sim_t: float) -> None:
        if self.last_ns and now - self.last_ns >= 2 * self.period_ns:
            self.count += 1
            self.longest.add((now - self.last_ns) // 1000, now, sim_t)
        self.last_ns = now

    def summary(self, origin_ns: int) -> dict[str, object]:
        return {"count": self.count, "longest": self.longest.rows(1e-3, origin_ns)}


class LagRecord:
    def __init__(self) -> None:
        self.events = 0
        self.periods = 0  # whole periods not simulated, in all
        self.origin_ns = 0  # wall time of the run's start (set by the node)
        self._pending_frame = False
        self._pending_status = False
        self.longest = Longest()  # in periods

    def lost(self, periods: int, wall_ns: int, sim_t: float) -> None:
        self.events += 1
        self.periods += periods
        self._pending_frame = self._pending_status = True
        self.longest.add(periods, wall_ns, sim_t)

    def take_pending(self) -> bool:
        """For the next feedback frame: True once after a lag."""
        pending, self._pending_frame = self._pending_frame, False
        return pending

    def take_status(self) -> bool:
        pending, self._pending_status = self._pending_status, False
        return pending

    def summary(self, sim_t: float, period_s: float) -> dict[str, object]:
        lost_s = self.periods * period_s
        return {
            "lag_events": self.events,
            "periods_not_simulated": self.periods,
            "simulated_s": round(sim_t, 3),
            "not_simulated_s": round(lost_s, 3),
            "fraction_simulated": round(sim_t / (sim_t + lost_s), 4) if sim_t + lost_s else 1.0,
            "longest": self.longest.rows(period_s * 1e3, self.origin_ns),
            "origin_ns": self.origin_ns,  # CLOCK_MONOTONIC: the launcher aligns both nodes
        }
