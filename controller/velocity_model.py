"""Joint velocity from encoder angles with the nominal model and the applied torque.

Per joint a three-state observer (angle, velocity, acceleration bias): the prediction
integrates the nominal model's acceleration M^-1 (tau - C - D - h - F) under the torque
held over the last period plus the bias; the encoder residual corrects all three.  The
bias absorbs what the model gets wrong (parameter error, a current), so the correction
can be slower than the alpha-beta tracker's -- less quantisation noise in the velocity --
without the alpha-beta's lag under acceleration.  Gains: all three observer poles at
r = exp(-2 pi bandwidth dt) (critically damped), computed once by pole placement.

Start-up: the bias starts at zero, while the nominal model's static error (gravity and
buoyancy with +-30 % masses: ~20 N m on joint 1) is there from the first sample; at 8 Hz the
bias takes ~0.1 s to learn it and the arm is thrown off the reference meanwhile.  With
``start_bandwidth_hz`` the observer starts that fast and its bandwidth decays exponentially
(time constant ``start_s``) to ``bandwidth_hz``: a fast first estimate, the quiet observer
for the rest of the run.  The gains of that schedule are tabulated at build time, one entry
per period for five time constants; the loop only indexes the table.

Command latency (real time): the torque computed from the sample at t_k reaches the plant
L later, so over the period that ends at the next sample the plant held the torque before
it for L and the new one for the rest.  ``update`` takes the fraction of the gap that the
previous torque still acted (``held_fraction``, from the measured feedback age; 0 in
lockstep, where the plant waits for the torque) and predicts with the mean torque
phi * tau_older + (1 - phi) * tau: exact for the velocity, within h^2 phi (1 - phi) / 2 of
the acceleration change for the angle.
"""

from __future__ import annotations

import math

import numpy as np

from controller.velocity import JointEstimate
from uwarm_common.arm_model import ArmParams, arm_accelerations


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


class ModelAidedVelocity(JointEstimate):
    """Same interface as ``AlphaBetaVelocity``; reads the applied torque from ``torque``
    (the law workspace's list, which holds the torque sent in the previous period)."""

    def __init__(self, nominal: ArmParams, bandwidth_hz: float, dt: float,
                 torque: list[float], start_bandwidth_hz: float = 0.0,
                 start_s: float = 0.2) -> None:
        super().__init__(bandwidth_hz, dt)
        if start_bandwidth_hz < 0 or start_s <= 0:
            raise ValueError("start_bandwidth_hz must be >= 0 and start_s > 0")
        self.nominal = nominal
        self.k1, self.k2, self.k3 = observer_gains(math.exp(-2.0 * math.pi * bandwidth_hz * dt))
        self.schedule = [(self.k1, self.k2, self.k3)]
        if start_bandwidth_hz > bandwidth_hz:
            decay = start_bandwidth_hz - bandwidth_hz
            self.schedule = [observer_gains(math.exp(-2.0 * math.pi * dt * (
                bandwidth_hz + decay * math.exp(-k * dt / start_s))))
                for k in range(round(5.0 * start_s / dt))] + self.schedule
        self.samples = 0  # periods since the start: the schedule's index
        self.torque = torque
        self.older = [0.0, 0.0]  # the torque held before ``torque`` (its latency's share)
        self.bias = [0.0, 0.0]

    def reset(self) -> None:
        super().reset()
        self.bias[0] = self.bias[1] = 0.0
        self.older[0] = self.older[1] = 0.0
        self.samples = 0

    def update(self, q1: float, q2: float, steps: int = 1, held_fraction: float = 0.0) -> None:
        """``held_fraction``: share of the gap during which the plant still held the torque
        before the last command (the last command's latency / the gap), in [0, 1]."""
        if not self.started:
            self.position[0], self.position[1] = q1, q2
            self.velocity[0] = self.velocity[1] = 0.0
            self.bias[0] = self.bias[1] = 0.0
            self.samples = 0
            self.older[0], self.older[1] = self.torque[0], self.torque[1]
            self.started = True
            return
        h = self.dt * steps
        self.samples += steps
        last = len(self.schedule) - 1
        self.k1, self.k2, self.k3 = k1, k2, k3 = self.schedule[
            self.samples if self.samples < last else last]
        p, v, b = self.position, self.velocity, self.bias
        tau, old = self.torque, self.older
        phi = held_fraction
        k = self.nominal.coefficients  # the paper model's (arm_accelerations: no wrapper)
        if phi > 0.0:
            a = arm_accelerations(p[0], p[1], v[0], v[1], tau[0] + phi * (old[0] - tau[0]),
                                  tau[1] + phi * (old[1] - tau[1]), k, False, 0.0, 0.0)
        else:
            a = arm_accelerations(p[0], p[1], v[0], v[1], tau[0], tau[1], k, False, 0.0, 0.0)
        old[0], old[1] = tau[0], tau[1]
        hh = h * h
        for i, z in ((0, q1), (1, q2)):  # the gains as locals: the loop reads no attribute
            acc = a[i] + b[i]
            predicted = p[i] + v[i] * h + 0.5 * acc * h * h
            residual = z - predicted
            p[i] = predicted + k1 * residual
            v[i] += acc * h + k2 * residual / h
            b[i] += k3 * residual / hh
