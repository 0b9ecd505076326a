"""The controller's computation for one period, with no I/O and no clock.

Encoder counts -> angles -> velocity estimate -> reference at t -> law -> torques.  Time
is counted in feedback periods, never read from a wall clock, so the same core gives the
same torques in the real-time node, in lockstep over a bus, in ``replay --rerun`` and in
the simulations: each hands it ``Sample``s (controller.contract) and calls ``step``.

``step(sample, active)`` owns what the callers used to count themselves:

- **the reference time**: periods since activation, the activating sample being t = 0
  (``start``); with ``from_plant_start`` the simulation's convention instead: active from
  the plant's first tick, the first sample's periods count (t = k T at tick k);
- **the periods the estimate spans**: the sample's, 1 right after the estimate restarted;
- **the estimate across activation**: in real time it follows the free arm while the torque
  is off (``active`` False) and goes on when the law starts; after a gap in the feedback
  (``lost``), or in lockstep, it starts afresh;
- **a resume after a gap** (``ResumeRamp``): longer than its limit, the law is re-seeded and
  its torque ramps up.

Params at a cycle boundary: ``law_params`` is what the law steps with; ``use_params``
replaces it between two steps (same law: the law's state goes on; another law: it starts
afresh, as an operator's law change does).

**The workspace** (``Workspace``): what a law step (``controller.laws.steps``) reads back and
writes: sized once, reset in place, never reallocated.

**The velocity estimate**, one of two estimators of the same interface (config
``velocity_estimator``):

*``AlphaBetaVelocity``*: joint velocity from encoder angles, an alpha-beta tracker per
joint.  A raw backward difference of 2^20-count encoders at 1 kHz has ~6e-3 rad/s quantization
noise and no smoothing; the alpha-beta (constant-velocity Kalman steady-state) tracker
predicts, then corrects by the residual.  Parameterised by a bandwidth so it is tuned in Hz;
critically damped: alpha = 1 - r^2, beta = (1 - r)^2 with r = exp(-w dt).

*``ModelAidedVelocity``*: joint velocity from encoder angles with the nominal model and the
applied torque.  Per joint a three-state observer (angle, velocity, acceleration bias):
the prediction integrates the nominal model's acceleration M^-1 (tau - C - D - h - F) under
the torque held over the last period plus the bias; the encoder residual corrects all
three.  The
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
from typing import TYPE_CHECKING

import numpy as np

from controller.contract import Sample
from controller.laws import LawParams, make_law
from controller.laws.steps import reference
from controller.supervisor import ResumeRamp
from controller.trajectory import Trajectory
from uwarm_common.arm_model import ArmParams, arm_accelerations, mass_matrix

if TYPE_CHECKING:
    from controller.config import ControllerConfig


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


class JointEstimate:
    """What both velocity estimators (``AlphaBetaVelocity``, ``ModelAidedVelocity``) hold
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


class ControllerCore:
    def __init__(self, law: LawParams, nominal: ArmParams, trajectory: Trajectory,
                 period: float, counts_per_rev: int, velocity_bandwidth_hz: float,
                 velocity_estimator: str = "alpha_beta", compensate_bias: bool = False,
                 velocity_start: tuple[float, float] = (0.0, 0.2),
                 resume: ResumeRamp | None = None, follows_free_arm: bool = False) -> None:
        """``velocity_start``: (start bandwidth [Hz], decay time constant [s]) of the model
        observer's start-up schedule; bandwidth 0: none.  ``resume``: the re-seed and ramp
        after a gap (None: none).  ``follows_free_arm``: real time, the estimate carries on
        across activation (lockstep: it starts afresh)."""
        self.law_params = law
        self.law = make_law(law, nominal)
        self.trajectory = trajectory
        self.ref_coefficients = trajectory.coefficients()  # what laws.steps.reference reads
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
        self.resume = resume or ResumeRamp(1 << 62, 1)
        self.follows_free_arm = follows_free_arm
        self.ref = [0.0] * 6
        self.q = [0.0, 0.0]
        self.qd = [0.0, 0.0]
        self._latency = 0.0  # of the torque computed at the previous sample [s]
        self.ref_cycles = 0  # reference periods since activation (0: the next sample is t=0)
        self.from_plant_start = False  # the first sample's periods count (the simulation)
        self.tracking = False  # the estimate follows the arm in an unbroken run of samples
        self._restarted = True  # the estimate starts afresh: the next sample spans 1 period

    @classmethod
    def of(cls, cfg: ControllerConfig, counts_per_rev: int) -> ControllerCore:
        """The core a controller config describes (the node's, replay's, the simulations')."""
        return cls(cfg.law, cfg.nominal, cfg.trajectory, cfg.period, counts_per_rev,
                   cfg.velocity_bandwidth_hz, cfg.velocity_estimator, cfg.compensate_bias,
                   (cfg.velocity_start_bandwidth_hz, cfg.velocity_start_s),
                   ResumeRamp(cfg.resume_gap_periods,
                              round(cfg.resume_ramp_ms * 1e-3 * cfg.rate_hz)),
                   follows_free_arm=not cfg.lockstep)

    # ------------------------------------------------------------------ one period
    def step(self, sample: Sample, active: bool, latency_s: float = 0.0,
             running: bool = True) -> list[float]:
        """One feedback sample.  ``active``: the torque is on (the law steps; else only the
        estimate follows the arm and the torque is zero).  ``latency_s``: how long after its
        sample instant this torque acts (``Sample.latency``; 0 in lockstep).  ``running``:
        the reference advances (an operator's HOLD stops it)."""
        if not active:
            if not self.tracking:
                self.restart()
                self.tracking = self.follows_free_arm
            self.observe(sample.counts1, sample.counts2, self._periods(sample), latency_s)
            return self.ws.tau
        steps = self._periods(sample)
        if self.ref_cycles and self.resume.gap(steps):
            self.reset()  # resume from what we measure now, not from the gap
        t = self._advance(steps, sample.periods, running)
        tau = self.from_counts(t, sample.counts1, sample.counts2, steps, latency_s)
        self.scale_output(self.resume.scale())
        self.tracking = self.follows_free_arm
        return tau

    def step_state(self, q1: float, q2: float, qd1: float, qd2: float, periods: int = 1
                   ) -> list[float]:
        """The law on a known state (the simulation's ideal measurement), active."""
        return self.from_state(self._advance(periods, periods, True), q1, q2, qd1, qd2)

    def _advance(self, steps: int, periods: int, running: bool) -> float:
        """The reference time of this sample [s]."""
        if running:
            if self.ref_cycles:
                self.ref_cycles += steps
            else:
                self.ref_cycles = periods if self.from_plant_start else 1
        return (self.ref_cycles - 1) * self.period

    @property
    def ref_time(self) -> float:
        """The reference time of the last step [s] (-T before the first)."""
        return (self.ref_cycles - 1) * self.period

    def _periods(self, sample: Sample) -> int:
        if self._restarted:
            self._restarted = False
            return 1
        return sample.periods

    # ------------------------------------------------------------------ life
    def start(self, from_plant_start: bool = False) -> None:
        """Torque on: the law and the reference start afresh; the estimate goes on when it
        followed the free arm (the arm moves on its own before it is enabled: an estimate
        that starts at zero velocity then is wrong by that motion), else afresh too.
        ``from_plant_start``: the reference started a period before the first sample."""
        self.ref_cycles = 0
        self.from_plant_start = from_plant_start
        if self.tracking:
            self.ws.reset()
        else:
            self.restart()

    def lost(self) -> None:
        """A gap in the feedback: the estimate starts afresh on the next sample."""
        self.tracking = False

    def restart(self) -> None:
        self.reset()
        self._restarted = True

    def use_params(self, params: LawParams) -> None:
        """Between two steps (a cycle boundary): the law steps with ``params`` from the next
        step on.  The same law goes on from its state (a calibration); another starts
        afresh (an operator's law change)."""
        same = params.law == self.law_params.law
        self.law_params = params
        self.law = make_law(params, self.law.nominal)
        if not same:
            self.ws.reset()

    def set_law(self, law: LawParams) -> None:
        """Another law (the operator's choice): it starts afresh."""
        self.law_params = law
        self.law = make_law(law, self.law.nominal)
        self.ws.reset()

    # ------------------------------------------------------------------ the pieces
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

    def observe(self, counts1: float, counts2: float, steps: int = 1,
                latency_s: float = 0.0) -> None:
        """A feedback sample while the torque is off (any state but ACTIVE): the estimate
        tracks the free arm; the torque sent now is zero (enable off)."""
        self._estimate(counts1 * self.rad_per_count, counts2 * self.rad_per_count, steps)
        self._latency = latency_s
        self.ws.tau[0] = self.ws.tau[1] = 0.0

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
        # the real gap changed nothing measurable (uwarm_hil.simulation.timing, RESULTS.md)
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
        m11, m12, m22 = mass_matrix(math.cos(q2), self.law.nominal.coefficients, False)
        ws = self.ws
        ws.bias_torque[0] = m11 * bias[0] + m12 * bias[1]
        ws.bias_torque[1] = m12 * bias[0] + m22 * bias[1]

    def from_state(self, t: float, q1: float, q2: float, qd1: float, qd2: float) -> list[float]:
        self.q[0], self.q[1], self.qd[0], self.qd[1] = q1, q2, qd1, qd2
        c = self.ref_coefficients
        if c is None:  # a reference of another shape (a campaign's)
            self.trajectory.sample(t, self.ref)
        else:
            reference(c[0], c[1], c[2], c[3], c[4], c[5], c[6], t, self.ref)
        return self.law.step(self.ws, q1, q2, qd1, qd2, self.ref, self.period)
