"""Joint velocity from encoder angles with the nominal model and the applied torque.

Per joint a three-state observer (angle, velocity, acceleration bias): the prediction
integrates the nominal model's acceleration M^-1 (tau - C - D - h - F) under the torque
held over the last period plus the bias; the encoder residual corrects all three.  The
bias absorbs what the model gets wrong (parameter error, a current), so the correction
can be slower than the alpha-beta tracker's -- less quantisation noise in the velocity --
without the alpha-beta's lag under acceleration.  Gains: all three observer poles at
r = exp(-2 pi bandwidth dt) (critically damped), computed once by pole placement.
"""

from __future__ import annotations

import math

import numpy as np

from uwarm_common.arm_model import ArmParams, accelerations


def observer_gains(r: float) -> tuple[float, float, float]:
    """(k1, k2, k3) for x+ = x- + k (z - q-), x- = F x with dt = 1, F the constant-
    acceleration transition; the error dynamics (I - k H) F has every pole at r."""
    f = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    hf = np.array([1.0, 1.0, 0.5])  # H F with H = [1, 0, 0]

    def poly(k: np.ndarray) -> np.ndarray:
        return np.poly(f - np.outer(k, hf))[1:]

    # det(zI - F + k HF) is affine in k: solve from four evaluations
    base = poly(np.zeros(3))
    columns = np.stack([poly(np.eye(3)[i]) - base for i in range(3)], axis=1)
    target = np.poly([r, r, r])[1:]
    k = np.linalg.solve(columns, target - base)
    return float(k[0]), float(k[1]), float(k[2])


class ModelAidedVelocity:
    """Same interface as ``AlphaBetaVelocity``; reads the applied torque from ``torque``
    (the law workspace's list, which holds the torque sent in the previous period)."""

    def __init__(self, nominal: ArmParams, bandwidth_hz: float, dt: float,
                 torque: list[float]) -> None:
        if bandwidth_hz <= 0 or dt <= 0:
            raise ValueError("bandwidth_hz and dt must be > 0")
        self.nominal = nominal
        self.k1, self.k2, self.k3 = observer_gains(math.exp(-2.0 * math.pi * bandwidth_hz * dt))
        self.dt = dt
        self.torque = torque
        self.position = [0.0, 0.0]
        self.velocity = [0.0, 0.0]
        self.bias = [0.0, 0.0]
        self.started = False

    def reset(self) -> None:
        self.started = False
        self.velocity[0] = self.velocity[1] = 0.0
        self.bias[0] = self.bias[1] = 0.0

    def update(self, q1: float, q2: float, steps: int = 1) -> None:
        if not self.started:
            self.position[0], self.position[1] = q1, q2
            self.velocity[0] = self.velocity[1] = 0.0
            self.bias[0] = self.bias[1] = 0.0
            self.started = True
            return
        h = self.dt * steps
        p, v, b = self.position, self.velocity, self.bias
        a = accelerations(p[0], p[1], v[0], v[1], self.torque[0], self.torque[1],
                          self.nominal, "paper")
        for i, z in ((0, q1), (1, q2)):
            acc = a[i] + b[i]
            predicted = p[i] + v[i] * h + 0.5 * acc * h * h
            residual = z - predicted
            p[i] = predicted + self.k1 * residual
            v[i] += acc * h + self.k2 * residual / h
            b[i] += self.k3 * residual / (h * h)
