"""The controller's own safety accounting, pure: no clock, no I/O, fixed-size state.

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

from uwarm_common.protocol import FaultReason

_NO_FAULT = FaultReason.NONE  # a module name: an enum member's lookup costs ~1 us here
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
