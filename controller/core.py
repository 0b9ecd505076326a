"""The controller's computation for one period, with no I/O and no clock.

Encoder counts -> angles -> alpha-beta velocity -> reference at t -> law -> torques.  Time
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
"""

from __future__ import annotations

import copy
import math
from typing import TYPE_CHECKING

from controller.contract import Sample
from controller.laws import LawParams, Workspace, make_law
from controller.supervisor import ResumeRamp
from controller.trajectory import Trajectory
from controller.velocity import AlphaBetaVelocity
from controller.velocity_model import ModelAidedVelocity
from uwarm_common.arm_model import ArmParams, mass_matrix

if TYPE_CHECKING:
    from controller.config import ControllerConfig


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
        self._rehearsal = Rehearsal(self.velocity)  # cache warming's copies, built once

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

    def rehearse(self) -> None:
        """Just before a deadline (the real-time node's cache warming): ``Rehearsal``."""
        self._rehearsal.run(self)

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
        self.trajectory.sample(t, self.ref)
        return self.law.step(self.ws, q1, q2, qd1, qd2, self.ref, self.period)


class Rehearsal:
    """The estimate's update, the bias cancellation, the reference and the law once on
    copies of their own, from the core's last step, just before a deadline: the cycle then
    finds their code and data in the caches.  Nothing the core computes with changes
    (tests/unit/test_core_rehearsal.py)."""

    def __init__(self, velocity: AlphaBetaVelocity | ModelAidedVelocity) -> None:
        self.ws = Workspace()
        self.ref = [0.0] * 6
        self.velocity = sv = copy.copy(velocity)
        sv.position, sv.velocity = [0.0, 0.0], [0.0, 0.0]
        if isinstance(sv, ModelAidedVelocity):  # its own state, the scratch law's torque
            sv.bias, sv.older, sv.torque = [0.0, 0.0], [0.0, 0.0], self.ws.tau

    def run(self, core: ControllerCore) -> None:
        v, sv, q, qd = core.velocity, self.velocity, core.q, core.qd
        sv.position[0], sv.position[1] = v.position[0], v.position[1]
        sv.velocity[0], sv.velocity[1] = v.velocity[0], v.velocity[1]
        sv.started = True
        if isinstance(sv, ModelAidedVelocity) and isinstance(v, ModelAidedVelocity):
            sv.bias[0], sv.bias[1] = v.bias[0], v.bias[1]
            sv.older[0], sv.older[1] = v.older[0], v.older[1]
            sv.samples = v.samples
            sv.update(q[0], q[1], 1, 0.5)
            if core.compensate_bias:
                mass_matrix(math.cos(q[1]), core.law.nominal.coefficients, False)
        else:
            sv.update(q[0], q[1], 1)
        core.trajectory.sample(core.ref_time, self.ref)
        core.law.step(self.ws, q[0], q[1], qd[0], qd[1], core.ref, core.period)
