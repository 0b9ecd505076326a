"""Boundary-layer SMC, the baseline practitioners use: tau = tau_eq + K sat(s / phi).

The conventional SMC's surface s = e' + lam e and gain K, with sign(s) replaced by the
saturation sat(s / phi) (linear inside |s| < phi): the same switching authority, no
chattering from a discontinuity, a bounded residual |s| <~ phi.
"""

from __future__ import annotations

from controller.laws.common import (
    apply_limit,
    equivalent_control,
    reject_non_finite,
    update_surface,
)
from controller.laws.params import LawParams
from controller.laws.workspace import Workspace
from uwarm_common.arm_model import ArmParams

NO_INTEGRAL = (0.0, 0.0)


def saturation(x: float) -> float:
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


class BoundaryLayerSmc:
    name = "smc_boundary"

    def __init__(self, params: LawParams, nominal: ArmParams) -> None:
        self.params = params
        self.nominal = nominal
        self._inv_phi = 1.0 / params.phi

    def step(self, ws: Workspace, q1: float, q2: float, qd1: float, qd2: float,
             ref: list[float], dt: float) -> list[float]:
        p = self.params
        if reject_non_finite(ws, q1, q2, qd1, qd2):
            return ws.tau
        e1, e2, ed1, ed2 = equivalent_control(ws, self.nominal, p.lam, NO_INTEGRAL, q1, q2,
                                              qd1, qd2, ref)
        beta = dt / (p.sdot_filter_tau + dt)
        for i, e, ed in ((0, e1, ed1), (1, e2, ed2)):
            s = ed + p.lam[i] * e
            update_surface(ws, i, s, p, beta, dt)
            tau = ws.tau_eq[i] + p.smc_gain[i] * saturation(s * self._inv_phi)
            apply_limit(ws, i, tau, p.tau_max[i])
        ws.started = True
        return ws.tau
