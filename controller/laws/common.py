"""Pieces the sliding-mode laws share, as plain functions over the workspace.

tau_eq (Eq. 23) = M^ (q_d'' + lam1 e' + lam2 e) + C^ + D^ + h^ + F^ from the *nominal* model at
the measured state (lam2 = 0 for a surface without integral).  s' is a first-order low-pass
filtered backward difference of s; the Lyapunov reaching condition s s' <= -eta |s| (Eq. 27)
is checked outside a small band and its violations counted.  Torques are clamped to the
actuator limits; the integral of a PID surface is frozen while its joint saturates
(conditional integration) and bounded.  The torque the clamp sees includes the bias
cancellation (``Workspace.bias_torque``), so the integral cannot wind up behind it.

Written for two callers: CPython in the node (``ws`` a ``Workspace``, ``g`` ``Gains``, ``k``
the nominal ``ArmParams.coefficients``) and numba in the batch simulator (the same names as
fields of record arrays).  So: plain arithmetic, attribute and index reads, no objects made.

``Workspace``: what a law step reads back and writes: sized once, reset in place, never
reallocated.
"""

from __future__ import annotations

import math
from typing import Any

from uwarm_common.arm_model import arm_terms


def sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def reject_non_finite(ws: Any, q1: float, q2: float, qd1: float, qd2: float) -> bool:
    """True (and zero torque, flagged) when a measurement is NaN or infinite."""
    if math.isfinite(q1) and math.isfinite(q2) and math.isfinite(qd1) and math.isfinite(qd2):
        return False
    ws.non_finite = True
    ws.tau[0] = ws.tau[1] = 0.0
    return True


def equivalent_control(ws: Any, k: Any, lam: Any, lam2: Any, q1: float, q2: float,
                       qd1: float, qd2: float, ref: Any) -> tuple[float, float, float, float]:
    """Eq. 23 into ``ws.tau_eq`` (and e into ``ws.e``); returns (e1, e2, e1', e2')."""
    e1, e2 = ref[0] - q1, ref[1] - q2
    ed1, ed2 = ref[2] - qd1, ref[3] - qd2
    ws.e[0], ws.e[1] = e1, e2
    m11, m12, m22, c1, c2, d1, d2, h1, h2, f1, f2 = arm_terms(q1, q2, qd1, qd2, k, False,
                                                             0.0, 0.0)
    v1 = ref[4] + lam[0] * ed1 + lam2[0] * e1
    v2 = ref[5] + lam[1] * ed2 + lam2[1] * e2
    ws.tau_eq[0] = m11 * v1 + m12 * v2 + c1 + d1 + h1 + f1
    ws.tau_eq[1] = m12 * v1 + m22 * v2 + c2 + d2 + h2 + f2
    return e1, e2, ed1, ed2


def update_surface(ws: Any, i: int, s: float, g: Any, beta: float, dt: float) -> float:
    """Store s, filter s' and check Eq. 27; returns s'."""
    if ws.started:
        raw = (s - ws.s[i]) / dt
        sdot = ws.sdot[i] + beta * (raw - ws.sdot[i])
        if abs(s) > g.band:
            ws.lyapunov_checked += 1
            if s * sdot > -g.eta * abs(s):
                ws.lyapunov_violations += 1
    else:
        sdot = 0.0
    ws.s[i] = s
    ws.sdot[i] = sdot
    return sdot


def apply_limit(ws: Any, i: int, tau: float, limit: float) -> bool:
    """Clamp into ``ws.tau[i]``; returns whether the joint saturated."""
    if not math.isfinite(tau):
        ws.non_finite = True
        tau = 0.0
    saturated = tau > limit or tau < -limit
    ws.tau[i] = limit if tau > limit else (-limit if tau < -limit else tau)
    ws.saturated[i] = saturated
    return saturated


def integrate_error(ws: Any, i: int, e: float, dt: float, bound: float) -> None:
    integral = ws.integral[i] + e * dt
    ws.integral[i] = bound if integral > bound else (-bound if integral < -bound else integral)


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
