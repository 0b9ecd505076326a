"""The water current: part of the plant model (physics), not a fault.

The current is uniform in the arm's plane: a constant part plus a first-order Gauss-Markov
part per axis, u' = -u / tau + sigma sqrt(2 / tau) w (stationary standard deviation sigma).
Its effect is drag on the relative velocity; the Froude-Krylov force of an accelerating
current is neglected (the Gauss-Markov part is slow).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import ClassVar

from uwarm_common.config import Bounds, Range, check_bounds, require


@dataclass(frozen=True)
class CurrentConfig:
    speed: float = 0.0  # constant part [m/s]
    direction_deg: float = 0.0  # from +x, in the arm's plane
    gm_sigma: float = 0.0  # Gauss-Markov standard deviation per axis [m/s]
    gm_tau: float = 5.0  # its correlation time [s]
    seed: int = 3

    BOUNDS: ClassVar[Bounds] = {
        "speed": Range(0.0, 10.0, unit="m/s"),  # as --current
        "direction_deg": Range(-360.0, 360.0, unit="deg"),
        "gm_sigma": Range(0.0, 10.0, unit="m/s"),
        "gm_tau": Range(0.0, 1e6, low_open=True, unit="s"),
        "seed": Range(0, 2**63 - 1),
    }

    def __post_init__(self) -> None:
        require(self.speed >= 0 and self.gm_sigma >= 0, "current speed, gm_sigma must be >= 0")
        require(self.gm_tau > 0, "gm_tau must be > 0")
        check_bounds(self, self.BOUNDS)

    @property
    def active(self) -> bool:
        return self.speed > 0 or self.gm_sigma > 0



class Current:
    """The water current's (x, y) velocity, stepped once per period."""

    def __init__(self, cfg: CurrentConfig) -> None:
        self.cfg = cfg
        a = math.radians(cfg.direction_deg)
        self.base = (cfg.speed * math.cos(a), cfg.speed * math.sin(a))
        self.gm = [0.0, 0.0]
        self._rng = random.Random(cfg.seed)

    def step(self, dt: float) -> tuple[float, float]:
        c = self.cfg
        if c.gm_sigma > 0:
            k = dt / c.gm_tau
            g = c.gm_sigma * math.sqrt(2.0 * k)
            for i in (0, 1):
                self.gm[i] += -self.gm[i] * k + g * self._rng.gauss(0.0, 1.0)
        return self.base[0] + self.gm[0], self.base[1] + self.gm[1]
