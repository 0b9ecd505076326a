"""Whether the emulator kept real time: the whole periods it could not simulate, when, and
the flags that say so on the bus (pure bookkeeping, fixed size).

An emulator that stalls (a loaded host, SIGSTOP, a VM pause) is not an arm that misbehaves:
it says so on its next feedback frame (the lagging flag: count it as one period) and in its
next status frame, so the controller and the launcher can tell a
starved emulator from a failing arm.
"""

from __future__ import annotations

LAG_EVENTS = 32  # the longest lags kept for the summary


class LagRecord:
    def __init__(self) -> None:
        self.events = 0
        self.periods = 0  # whole periods not simulated, in all
        self.origin_ns = 0  # wall time of the run's start (set by the node)
        self._pending_frame = False
        self._pending_status = False
        self._len = [0] * LAG_EVENTS  # periods, longest first
        self._wall = [0] * LAG_EVENTS  # wall time it ended [ns]
        self._sim = [0.0] * LAG_EVENTS  # the arm's time then [s]

    def lost(self, periods: int, wall_ns: int, sim_t: float) -> None:
        self.events += 1
        self.periods += periods
        self._pending_frame = self._pending_status = True
        if periods > self._len[-1]:
            i = LAG_EVENTS - 1
            while i > 0 and self._len[i - 1] < periods:
                self._len[i], self._wall[i], self._sim[i] = (self._len[i - 1],
                                                             self._wall[i - 1], self._sim[i - 1])
                i -= 1
            self._len[i], self._wall[i], self._sim[i] = periods, wall_ns, sim_t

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
            "longest": [{"ms": round(n * period_s * 1e3, 3),
                         "at_s": round((w - self.origin_ns) * 1e-9, 3) if self.origin_ns
                         else None, "sim_t_s": round(s, 3)}
                        for n, w, s in zip(self._len, self._wall, self._sim, strict=True)
                        if n][:10],
        }
