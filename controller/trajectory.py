"""The paper's reference: q1 cosine-type, q2 sine-type, from rest at q = 0.

q1d = A1 (1 - cos wt), q2d = A2 sin wt.  This is the only reading of "cosine and sine
trajectories with zero initial conditions" that starts at q = 0 (docs/paper-errata.md E15).  With
A1 = A2 the reference is a circle in the joint plane, centred at (A1, 0); the tip path in
x-y is the image of that circle, a closed curve that is not exactly a circle.
q2d starts with speed A2 w, so the arm must accelerate at once: the initial transient is
part of what the laws are compared on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from controller.laws.steps import reference
from uwarm_common.config import Bounds, Range, check_bounds

Coefficients = tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True)
class Trajectory:
    amplitude1: float = 0.5  # [rad]
    amplitude2: float = 0.5  # [rad]
    period: float = 10.0  # [s]

    BOUNDS: ClassVar[Bounds] = {"amplitude1": Range(-math.pi, math.pi, unit="rad"),
                                "amplitude2": Range(-math.pi, math.pi, unit="rad"),
                                "period": Range(0.0, 1e6, low_open=True, unit="s")}

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)

    def coefficients(self) -> Coefficients | None:
        """What ``laws.steps.reference`` reads, the node's core and the batch alike (computed
        once, not per period).  A reference of another shape (a subclass) returns None: it
        is sampled through ``sample``."""
        return self._circle()

    def _circle(self) -> Coefficients:
        """(A1, A2, w, A1 w, A2 w, A1 w^2, -A2 w^2)."""
        w = 2.0 * math.pi / self.period
        a1w, a2w = self.amplitude1 * w, self.amplitude2 * w
        return (self.amplitude1, self.amplitude2, w, a1w, a2w, a1w * w,
                -self.amplitude2 * w * w)

    def sample(self, t: float, out: list[float]) -> None:
        """Writes (q1d, q2d, q1d', q2d', q1d'', q2d'') at time t into ``out``."""
        reference(*self._circle(), t, out)
