"""The documented gain procedure: switching gains sized to the model-error bound (Eq. 29).

Eq. 29 asks the switching gain to dominate the uncertainty  M~ (q_d'' + ...) + C~ + h~ + D~
+ F~.  We evaluate that bound along the reference itself: for each joint the largest
|tau_true - tau_nominal| of the inverse dynamics at (q_d, q_d', q_d'') over one period, times
a safety margin.  Every law gets the same switching amplitude from it (SMC K = SM-PIDFC N1),
the same lambda, and the two SM-PIDFC variants the same fuzzy system and N2 = N1 / s_scale
(the linear part equals the switching part where the fuzzy input saturates).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from controller.laws import LawName, LawParams
from controller.trajectory import Trajectory
from uwarm_common.arm_model import ArmParams, Model, terms


def inverse_dynamics(q: list[float], qd: list[float], qdd: list[float], arm: ArmParams,
                     model: Model) -> tuple[float, float]:
    t = terms(q[0], q[1], qd[0], qd[1], arm, model)
    return (t.m11 * qdd[0] + t.m12 * qdd[1] + t.c1 + t.d1 + t.h1 + t.f1,
            t.m12 * qdd[0] + t.m22 * qdd[1] + t.c2 + t.d2 + t.h2 + t.f2)


def uncertainty_bound(trajectory: Trajectory, true_arm: ArmParams, true_model: Model,
                      nominal: ArmParams, samples: int = 2000) -> tuple[float, float]:
    ref = [0.0] * 6
    worst = np.zeros(2)
    for t in np.linspace(0.0, trajectory.period, samples, endpoint=False):
        trajectory.sample(float(t), ref)
        q, qd, qdd = ref[0:2], ref[2:4], ref[4:6]
        a = inverse_dynamics(q, qd, qdd, true_arm, true_model)
        b = inverse_dynamics(q, qd, qdd, nominal, "paper")
        worst = np.maximum(worst, np.abs(np.subtract(a, b)))
    return float(worst[0]), float(worst[1])


def scaled_gains(base: LawParams, law: LawName, scale: float) -> LawParams:
    """The configured gains of ``law`` multiplied by ``scale`` (the Pareto sweep)."""
    return replace(base, law=law, smc_gain=_mul(base.smc_gain, scale), n1=_mul(base.n1, scale),
                   n2=_mul(base.n2, scale))


def _mul(v: tuple[float, float], k: float) -> tuple[float, float]:
    return (v[0] * k, v[1] * k)


def gains_from_bound(base: LawParams, law: LawName, bound: tuple[float, float],
                     margin: float = 1.5, scale: float = 1.0) -> LawParams:
    """One law's gains from the bound; ``scale`` multiplies them all (for the Pareto sweep)."""
    switching = (scale * margin * bound[0], scale * margin * bound[1])
    n2 = (switching[0] / base.fuzzy.s_scale, switching[1] / base.fuzzy.s_scale)
    return replace(base, law=law, smc_gain=switching, n1=switching, n2=n2)
