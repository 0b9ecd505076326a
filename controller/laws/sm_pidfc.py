"""SM-PIDFC (Eq. 20-21, 30): PID sliding surface, fuzzy-tuned gains, two switch functions.

s = e' + lam1 e + lam2 int(e) (lam2 = lam1^2 / 2), tau = tau_eq + k1 sw(s) + k2 s with
k1 = N1 kfuzz, k2 = N2 kfuzz and kfuzz = FIS(s, s') (Table 2, ``controller.fuzzy.fuzzy_gain``).
``sw`` is sign(s) for ``sm_pidfc_sign`` and exp(-alpha/|s|) sign(s), the paper's
anti-chattering switch, for ``sm_pidfc_exp``.  Anti-windup: the integral is frozen while the
joint's torque, bias cancellation included (``Workspace.bias_torque``), is beyond the
actuator limit.  The switch and the gain are flags of the law's gains (``Gains.exp``,
``Gains.fixed``: the registry's ``LawForm``).
"""

from __future__ import annotations

import math
from typing import Any

from controller.fuzzy import fuzzy_gain
from controller.laws.common import (
    apply_limit,
    equivalent_control,
    integrate_error,
    reject_non_finite,
    sign,
    update_surface,
)


def pid_step(g: Any, k: Any, ws: Any, q1: float, q2: float, qd1: float, qd2: float, ref: Any,
             dt: float) -> Any:
    """The SM-PIDFC laws' step (``g.exp``: the exp switch, else sign(s); ``g.fixed``: kfuzz
    held at ``g.kfixed``, else the tuner's): torques into ``ws.tau`` (returned)."""
    if reject_non_finite(ws, q1, q2, qd1, qd2):
        return ws.tau
    lam, lam2 = g.lam, g.lam2
    e1, e2, ed1, ed2 = equivalent_control(ws, k, lam, lam2, q1, q2, qd1, qd2, ref)
    beta = dt / (g.sdot_tau + dt)
    for i, e, ed in ((0, e1, ed1), (1, e2, ed2)):
        s = ed + lam[i] * e + lam2[i] * ws.integral[i]
        sdot = update_surface(ws, i, s, g, beta, dt)
        kf = g.kfixed if g.fixed else fuzzy_gain(g, s, sdot)
        ws.kfuzz[i] = kf
        if g.exp:  # noqa: SIM108 (a branch, not a nested conditional expression)
            sw = math.exp(-g.alpha / abs(s)) * sign(s) if s != 0.0 else 0.0
        else:
            sw = sign(s)
        tau = ws.tau_eq[i] + g.n1[i] * kf * sw + g.n2[i] * kf * s - ws.bias_torque[i]
        if not apply_limit(ws, i, tau, g.tau_max[i]):  # conditional integration
            integrate_error(ws, i, e, dt, g.bound)
    ws.started = True
    return ws.tau
