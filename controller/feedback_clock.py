"""How many plant periods passed between two feedback samples, from their arrival times.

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
"""

from __future__ import annotations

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
