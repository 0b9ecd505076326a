"""SM-PIDFC (Eq. 20-21, 30): PID sliding surface, fuzzy-tuned gains, two switch functions.

s = e' + lam1 e + lam2 int(e) (lam2 = lam1^2 / 2), tau = tau_eq + k1 sw(s) + k2 s with
k1 = N1 kfuzz, k2 = N2 kfuzz and kfuzz = FIS(s, s') (Table 2).  ``sw`` is sign(s) for
``sm_pidfc_sign`` and exp(-alpha/|s|) sign(s), the paper's anti-chattering switch, for
``sm_pidfc_exp``.  Anti-windup: the integral is frozen while the joint's torque, bias
cancellation included (``Workspace.bias_torque``), is beyond the actuator limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from controller.fuzzy import FuzzyTuner
from controller.laws.common import (
    apply_limit,
    equivalent_control,
    integrate_error,
    reject_non_finite,
    sign,
    update_surface,
)
from controller.laws.params import LawParams
from controller.laws.workspace import Workspace
from uwarm_common.arm_model import ArmParams


class SmPidfc:
    name = "sm_pidfc_exp"

    def __init__(self, params: LawParams, nominal: ArmParams, smooth_switch: bool) -> None:
        self.params = params
        self.nominal = nominal
        self.fuzzy: Callable[[float, float], float] = FuzzyTuner(params.fuzzy)
        self.smooth_switch = smooth_switch
        self.name = "sm_pidfc_exp" if smooth_switch else "sm_pidfc_sign"
        self._lam2 = params.lam2  # computed once: the loop reads it every step

    def step(self, ws: Workspace, q1: float, q2: float, qd1: float, qd2: float,
             ref: list[float], dt: float) -> list[float]:
        p = self.params
        if reject_non_finite(ws, q1, q2, qd1, qd2):
            return ws.tau
        lam, lam2 = p.lam, self._lam2
        e1, e2, ed1, ed2 = equivalent_control(ws, self.nominal, lam, lam2, q1, q2, qd1, qd2,
                                              ref)
        beta = dt / (p.sdot_filter_tau + dt)
        # read once, not per joint (the same arithmetic; attribute chains cost here)
        fuzzy, smooth, alpha, n1, n2 = self.fuzzy, self.smooth_switch, p.alpha, p.n1, p.n2
        tau_eq, bias, integral, kfuzz = ws.tau_eq, ws.bias_torque, ws.integral, ws.kfuzz
        for i, e, ed in ((0, e1, ed1), (1, e2, ed2)):
            s = ed + lam[i] * e + lam2[i] * integral[i]
            sdot = update_surface(ws, i, s, p, beta, dt)
            kf = fuzzy(s, sdot)
            kfuzz[i] = kf
            if not smooth:
                sw = sign(s)
            elif s != 0.0:
                sw = math.exp(-alpha / abs(s)) * sign(s)
            else:
                sw = 0.0
            tau = tau_eq[i] + n1[i] * kf * sw + n2[i] * kf * s - bias[i]
            if not apply_limit(ws, i, tau, p.tau_max[i]):  # conditional integration
                integrate_error(ws, i, e, dt, p.integral_limit)
        ws.started = True
        return ws.tau


def sign_switch(params: LawParams, nominal: ArmParams) -> SmPidfc:
    return SmPidfc(params, nominal, smooth_switch=False)


def exp_switch(params: LawParams, nominal: ArmParams) -> SmPidfc:
    return SmPidfc(params, nominal, smooth_switch=True)
