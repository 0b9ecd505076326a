"""Joint velocity from encoder angles: an alpha-beta tracker per joint.

A raw backward difference of 2^20-count encoders at 1 kHz has ~6e-3 rad/s quantization
noise and no smoothing; the alpha-beta (constant-velocity Kalman steady-state) tracker
predicts, then corrects by the residual.  Parameterised by a bandwidth so it is tuned in Hz;
critically damped: alpha = 1 - r^2, beta = (1 - r)^2 with r = exp(-w dt).
"""

from __future__ import annotations

import math


class JointEstimate:
    """What both velocity estimators (this one, ``velocity_model.ModelAidedVelocity``) hold
    and how they start afresh: per joint the angle and the velocity, and whether the first
    sample came."""

    def __init__(self, bandwidth_hz: float, dt: float) -> None:
        if bandwidth_hz <= 0 or dt <= 0:
            raise ValueError("bandwidth_hz and dt must be > 0")
        self.dt = dt
        self.position = [0.0, 0.0]
        self.velocity = [0.0, 0.0]
        self.started = False

    def reset(self) -> None:
        self.started = False
        self.velocity[0] = self.velocity[1] = 0.0


class AlphaBetaVelocity(JointEstimate):
    def __init__(self, bandwidth_hz: float, dt: float) -> None:
        super().__init__(bandwidth_hz, dt)
        r = math.exp(-2.0 * math.pi * bandwidth_hz * dt)
        self.alpha = 1.0 - r * r
        self.beta = (1.0 - r) ** 2

    def update(self, q1: float, q2: float, steps: int = 1) -> None:
        """A new measurement ``steps`` periods after the previous one (>1 after lost frames)."""
        if not self.started:
            self.position[0], self.position[1] = q1, q2
            self.velocity[0] = self.velocity[1] = 0.0
            self.started = True
            return
        dt, a, b = self.dt * steps, self.alpha, self.beta
        for i, z in ((0, q1), (1, q2)):
            predicted = self.position[i] + self.velocity[i] * dt
            residual = z - predicted
            self.position[i] = predicted + a * residual
            self.velocity[i] += b * residual / dt
