"""The controller's computation for one period, with no I/O and no clock.

Encoder counts -> angles -> alpha-beta velocity -> reference at t -> law -> torques.  Time
is the cycle index times the period, never a wall clock, so the same core gives the same
torques in the real-time node, in lockstep over a bus, and in the in-process simulation.
"""

from __future__ import annotations

import math

from controller.laws import LawParams, Workspace, make_law
from controller.trajectory import Trajectory
from controller.velocity import AlphaBetaVelocity
from controller.velocity_model import ModelAidedVelocity
from uwarm_common.arm_model import ArmParams, terms


class ControllerCore:
    def __init__(self, law: LawParams, nominal: ArmParams, trajectory: Trajectory,
                 period: float, counts_per_rev: int, velocity_bandwidth_hz: float,
                 velocity_estimator: str = "alpha_beta", compensate_bias: bool = False,
                 velocity_start: tuple[float, float] = (0.0, 0.2)) -> None:
        """``velocity_start``: (start bandwidth [Hz], decay time constant [s]) of the model
        observer's start-up schedule; bandwidth 0: none."""
        self.law = make_law(law, nominal)
        self.trajectory = trajectory
        self.period = period
        self.rad_per_count = 2.0 * math.pi / counts_per_rev
        self.ws = Workspace()
        self.compensate_bias = compensate_bias
        self.velocity: AlphaBetaVelocity | ModelAidedVelocity
        if velocity_estimator == "model":  # reads the torque the law sent last period
            self.velocity = ModelAidedVelocity(nominal, velocity_bandwidth_hz, period,
                                               self.ws.tau, *velocity_start)
        else:
            self.velocity = AlphaBetaVelocity(velocity_bandwidth_hz, period)
        self.ref = [0.0] * 6
        self.q = [0.0, 0.0]
        self.qd = [0.0, 0.0]
        self._latency = 0.0  # of the torque computed at the previous sample [s]

    def reset(self) -> None:
        """Everything from scratch: the law and the velocity estimate."""
        self.ws.reset()
        self.velocity.reset()
        self._latency = 0.0

    def scale_output(self, k: float) -> None:
        """Scale the torque just computed (a ramp after a gap); the model observer reads the
        scaled one, as that is what the arm gets."""
        if k < 1.0:
            self.ws.tau[0] *= k
            self.ws.tau[1] *= k

    def activate(self) -> None:
        """Torque on: the law starts afresh; the velocity estimate goes on from what
        ``observe`` learnt while the torque was off (the arm moves on its own before it is
        enabled: an estimate that starts at zero velocity then is wrong by that motion)."""
        self.ws.reset()

    def observe(self, counts1: float, counts2: float, steps: int = 1,
                latency_s: float = 0.0) -> None:
        """A feedback sample while the torque is off (any state but ACTIVE): the estimate
        tracks the free arm; the torque sent now is zero (enable off)."""
        self._estimate(counts1 * self.rad_per_count, counts2 * self.rad_per_count, steps)
        self._latency = latency_s
        self.ws.tau[0] = self.ws.tau[1] = 0.0

    def set_law(self, law: LawParams) -> None:
        self.law = make_law(law, self.law.nominal)
        self.ws.reset()

    def from_counts(self, t: float, counts1: float, counts2: float, steps: int = 1,
                    latency_s: float = 0.0) -> list[float]:
        """``steps``: feedback periods since the previous sample (the counter step, or more
        after a plant stall).  ``latency_s``: how long after its sample instant the torque
        computed now will act on the plant (real time; 0 in lockstep): the model observer
        then knows how long the plant held the older torque."""
        q1 = counts1 * self.rad_per_count
        q2 = counts2 * self.rad_per_count
        self._estimate(q1, q2, steps)
        self._latency = latency_s
        if self.compensate_bias and isinstance(self.velocity, ModelAidedVelocity):
            self._bias_torque(q2, self.velocity.bias)
        # the law itself keeps dt = one period (the batch simulator mirrors that); giving it
        # the real gap changed nothing measurable (uwarm_hil.timing_sim, RESULTS.md)
        return self.from_state(t, q1, q2, self.velocity.velocity[0], self.velocity.velocity[1])

    def _estimate(self, q1: float, q2: float, steps: int) -> None:
        """The velocity estimate's update; the torque held over the gap is ``ws.tau``."""
        if isinstance(self.velocity, ModelAidedVelocity):
            held = self._latency / (self.period * steps)
            self.velocity.update(q1, q2, steps, held if held < 1.0 else 1.0)
        else:
            self.velocity.update(q1, q2, steps)

    def _bias_torque(self, q2: float, bias: list[float]) -> None:
        """M^ b into ``ws.bias_torque``: the law subtracts it before its actuator clamp, which
        cancels the acceleration the nominal model misses (a disturbance observer) and lets
        the integral's saturation check see it (anti-windup)."""
        t = terms(0.0, q2, 0.0, 0.0, self.law.nominal, "paper")
        ws = self.ws
        ws.bias_torque[0] = t.m11 * bias[0] + t.m12 * bias[1]
        ws.bias_torque[1] = t.m12 * bias[0] + t.m22 * bias[1]

    def from_state(self, t: float, q1: float, q2: float, qd1: float, qd2: float) -> list[float]:
        self.q[0], self.q[1], self.qd[0], self.qd[1] = q1, q2, qd1, qd2
        self.trajectory.sample(t, self.ref)
        return self.law.step(self.ws, q1, q2, qd1, qd2, self.ref, self.period)
