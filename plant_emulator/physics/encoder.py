"""The joints' incremental encoders: angle -> whole counts (floor), with optional Gaussian
noise (the measurement side of the fault options; seeded, so a lockstep run repeats)."""

from __future__ import annotations

import math
import random


class Encoder:
    def __init__(self, counts_per_rev: int, noise_counts: float, seed: int) -> None:
        self.counts_per_rad = counts_per_rev / (2.0 * math.pi)
        self.noise = noise_counts  # standard deviation [counts]
        self._rng = random.Random(seed)

    def counts(self, q1: float, q2: float) -> tuple[int, int]:
        """Both joint angles [rad] quantised to whole counts (floor, as an incremental
        encoder)."""
        c1 = q1 * self.counts_per_rad
        c2 = q2 * self.counts_per_rad
        noise = self.noise
        if noise > 0.0:
            c1 += self._rng.gauss(0.0, noise)
            c2 += self._rng.gauss(0.0, noise)
        return math.floor(c1), math.floor(c2)
