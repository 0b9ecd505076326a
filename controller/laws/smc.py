"""Sliding-mode control on the PD surface s = e' + lam e: tau = tau_eq + K sw(s).

One step, two switch functions: ``smc`` (the paper's baseline) switches with sign(s);
``smc_boundary`` (the baseline practitioners use) with the saturation sat(s / phi), linear
inside |s| < phi: the same switching authority, no chattering from a discontinuity, a bounded
residual |s| <~ phi.  Which switch is a flag of the law's gains (``Gains.sat``, from the
registry's ``LawForm``): a branch, cheaper in CPython than a call, and plain data for numba.
"""

from __future__ import annotations

from typing import Any

from controller.laws.common import (
    apply_limit,
    equivalent_control,
    reject_non_finite,
    sign,
    update_surface,
)

NO_INTEGRAL = (0.0, 0.0)


def pd_step(g: Any, k: Any, ws: Any, q1: float, q2: float, qd1: float, qd2: float, ref: Any,
            dt: float) -> Any:
    """The SMC laws' step (``g.sat``: sat(s / phi), else sign(s)): torques into ``ws.tau``
    (returned)."""
    if reject_non_finite(ws, q1, q2, qd1, qd2):
        return ws.tau
    lam = g.lam
    e1, e2, ed1, ed2 = equivalent_control(ws, k, lam, NO_INTEGRAL, q1, q2, qd1, qd2, ref)
    beta = dt / (g.sdot_tau + dt)
    for i, e, ed in ((0, e1, ed1), (1, e2, ed2)):
        s = ed + lam[i] * e
        update_surface(ws, i, s, g, beta, dt)
        if g.sat:
            x = s * g.inv_phi
            sw = 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
        else:
            sw = sign(s)
        apply_limit(ws, i, ws.tau_eq[i] + g.gain[i] * sw - ws.bias_torque[i], g.tau_max[i])
    ws.started = True
    return ws.tau
