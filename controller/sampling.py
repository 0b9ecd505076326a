"""What a feedback frame means, decided once, on the I/O side: a ``Sample``.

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
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.config import ControllerConfig
from controller.contract import Sample
from controller.feedback_clock import FeedbackClock
from uwarm_common.frames import JointFeedback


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
