"""What a law step reads back and writes: sized once, reset in place, never reallocated."""

from __future__ import annotations


class Workspace:
    def __init__(self) -> None:
        self.tau = [0.0, 0.0]
        self.tau_eq = [0.0, 0.0]
        self.s = [0.0, 0.0]
        self.sdot = [0.0, 0.0]
        self.kfuzz = [0.0, 0.0]
        self.e = [0.0, 0.0]
        self.integral = [0.0, 0.0]
        # subtracted from the law's torque before the actuator clamp (the core's bias
        # cancellation, M^ b): so the clamp, and the integral's saturation check, see it
        self.bias_torque = [0.0, 0.0]
        self.saturated = [False, False]
        self.started = False
        self.lyapunov_checked = 0
        self.lyapunov_violations = 0
        self.non_finite = False

    def reset(self) -> None:
        """Back to the initial state, in place (the lists keep their identity)."""
        for values in (self.tau, self.tau_eq, self.s, self.sdot, self.kfuzz, self.e,
                       self.integral, self.bias_torque):
            values[0] = values[1] = 0.0
        self.saturated[0] = self.saturated[1] = False
        self.started = False
        self.lyapunov_checked = self.lyapunov_violations = 0
        self.non_finite = False
