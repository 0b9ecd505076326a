"""The controller's computation for one period, with no I/O and no clock.

Encoder counts -> angles -> alpha-beta velocity -> reference at t -> law -> torques.  Time
is the cycle index times the period, never a wall clock, so the same core gives the same
torques in the real-time node, in lockstep over a bus, and in the in-process simulation.
"""

from __future__ import annotations

import math

from controller.laws import Law, LawParams, Workspace
from controller.trajectory import Trajectory
from controller.velocity import AlphaBetaVelocity
from uwarm_common.arm_model import ArmParams


class ControllerCore:
    def __init__(self, law: LawParams, nominal: ArmParams, trajectory: Trajectory,
                 period: float, counts_per_rev: int, velocity_bandwidth_hz: float) -> None:
        self.law = Law(law, nominal)
        self.trajectory = trajectory
        self.period = period
        self.rad_per_count = 2.0 * math.pi / counts_per_rev
        self.velocity = AlphaBetaVelocity(velocity_bandwidth_hz, period)
        self.ws = Workspace()
        self.ref = [0.0] * 6
        self.q = [0.0, 0.0]
        self.qd = [0.0, 0.0]

    def reset(self) -> None:
        self.ws.reset()
        self.velocity.reset()

    def set_law(self, law: LawParams) -> None:
        self.law = Law(law, self.law.nominal)
        self.ws.reset()

    def from_counts(self, t: float, counts1: float, counts2: float, steps: int = 1) -> list[float]:
        """``steps``: feedback periods since the previous sample (the counter step)."""
        q1 = counts1 * self.rad_per_count
        q2 = counts2 * self.rad_per_count
        self.velocity.update(q1, q2, steps)
        return self.from_state(t, q1, q2, self.velocity.velocity[0], self.velocity.velocity[1])

    def from_state(self, t: float, q1: float, q2: float, qd1: float, qd2: float) -> list[float]:
        self.q[0], self.q[1], self.qd[0], self.qd[1] = q1, q2, qd1, qd2
        self.trajectory.sample(t, self.ref)
        return self.law.step(self.ws, q1, q2, qd1, qd2, self.ref, self.period)
