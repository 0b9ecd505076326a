"""Sliding-mode control on the PD surface s = e' + lam e: tau = tau_eq + K sw(s).

One loop, two switch functions: ``smc`` (the paper's baseline) switches with sign(s);
``smc_boundary`` (the baseline practitioners use) with the saturation sat(s / phi), linear
inside |s| < phi: the same switching authority, no chattering from a discontinuity, a bounded
residual |s| <~ phi.  The switch is a plain function of one float, bound once at build time,
so the per-step cost is one call per joint either way.
"""

from __future__ import annotations

from collections.abc import Callable

from controller.laws.common import (
    apply_limit,
    equivalent_control,
    reject_non_finite,
    sign,
    update_surface,
)
from controller.laws.params import LawParams
from controller.laws.workspace import Workspace
from uwarm_common.arm_model import ArmParams

NO_INTEGRAL = (0.0, 0.0)


def boundary_layer(phi: float) -> Callable[[float], float]:
    """sat(s / phi) as one function of s (no second call in the loop)."""
    inv_phi = 1.0 / phi

    def sat(s: float) -> float:
        x = s * inv_phi
        return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)

    return sat


class SlidingModeControl:
    name = "smc"

    def __init__(self, params: LawParams, nominal: ArmParams,
                 switch: Callable[[float], float]) -> None:
        self.params = params
        self.nominal = nominal
        self.switch = switch

    def step(self, ws: Workspace, q1: float, q2: float, qd1: float, qd2: float,
             ref: list[float], dt: float) -> list[float]:
        p = self.params
        if reject_non_finite(ws, q1, q2, qd1, qd2):
            return ws.tau
        e1, e2, ed1, ed2 = equivalent_control(ws, self.nominal, p.lam, NO_INTEGRAL, q1, q2,
                                              qd1, qd2, ref)
        beta = dt / (p.sdot_filter_tau + dt)
        switch = self.switch
        for i, e, ed in ((0, e1, ed1), (1, e2, ed2)):
            s = ed + p.lam[i] * e
            update_surface(ws, i, s, p, beta, dt)
            apply_limit(ws, i, ws.tau_eq[i] + p.smc_gain[i] * switch(s) - ws.bias_torque[i],
                        p.tau_max[i])
        ws.started = True
        return ws.tau


class ConventionalSmc(SlidingModeControl):
    """The paper's baseline: K sign(s)."""

    name = "smc"

    def __init__(self, params: LawParams, nominal: ArmParams) -> None:
        super().__init__(params, nominal, sign)


class BoundaryLayerSmc(SlidingModeControl):
    """K sat(s / phi)."""

    name = "smc_boundary"

    def __init__(self, params: LawParams, nominal: ArmParams) -> None:
        super().__init__(params, nominal, boundary_layer(params.phi))
