"""Every law's step, and the pieces they share, as plain functions over the workspace.

One scalar source: the reference they track, every law's step, the pieces the steps share
and the fuzzy gain.  The node runs these functions in CPython (``ws`` the core's
``Workspace``, ``g`` the law's ``Gains``, ``k`` the nominal ``ArmParams.coefficients``) and
the batch simulator compiles the very same ones with numba (the same names as fields of
record arrays).  So: plain arithmetic, attribute and index reads, no objects made, no I/O,
clock, logging or allocation.  Each step reads the measured state and the reference and
writes torques (clamped to the actuator limits), s, s', kfuzz and monitors into ``ws``.

**The shared pieces.**  tau_eq (Eq. 23) = M^ (q_d'' + lam1 e' + lam2 e) + C^ + D^ + h^ + F^
from the *nominal* model at the measured state (lam2 = 0 for a surface without integral).
s' is a first-order low-pass filtered backward difference of s; the Lyapunov reaching
condition s s' <= -eta |s| (Eq. 27) is checked outside a small band and its violations
counted.  Torques are clamped to the actuator limits; the integral of a PID surface is
frozen while its joint saturates (conditional integration) and bounded.  The torque the
clamp sees includes the bias cancellation (``Workspace.bias_torque``), so the integral
cannot wind up behind it.

**SMC** (``pd_step``), on the PD surface s = e' + lam e: tau = tau_eq + K sw(s).  ``smc``
(the paper's baseline) switches with sign(s); ``smc_boundary`` (the baseline practitioners
use) with the saturation sat(s / phi), linear inside |s| < phi: the same switching
authority, no chattering from a discontinuity, a bounded residual |s| <~ phi.

**SM-PIDFC** (``pid_step``, Eq. 20-21, 30): s = e' + lam1 e + lam2 int(e) (lam2 = lam1^2 / 2),
tau = tau_eq + k1 sw(s) + k2 s with k1 = N1 kfuzz, k2 = N2 kfuzz and kfuzz = FIS(s, s')
(Table 2, ``fuzzy_gain`` below).  ``sw`` is sign(s) for ``sm_pidfc_sign`` and
exp(-alpha/|s|) sign(s), the paper's anti-chattering switch, for ``sm_pidfc_exp``;
``sm_pidfc_fixed`` (the ablation) holds kfuzz at a constant.  Anti-windup: the integral is
frozen while the joint's torque, bias cancellation included, is beyond the actuator limit.

Which switch and which gain are flags of the law's gains (``Gains.exp``, ``Gains.sat``,
``Gains.fixed``: the registry's ``LawForm``): a branch, cheaper in CPython than a call, and
plain data for numba.

**The fuzzy gain** (``kfuzz_exact``): the exact Mamdani min/max centroid of Table 2 in
closed form and plain floats, a few microseconds a call; the system itself (its sets, its
rules) and two reference evaluators (scikit-fuzzy, exact numpy) are ``controller.fuzzy``'s.
"""

from __future__ import annotations

import math
from typing import Any

from controller.fuzzy import K_SETS, RULES, FuzzyScaling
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


def reference(a1: float, a2: float, w: float, a1w: float, a2w: float, a1ww: float,
              a2ww: float, t: float, out: Any) -> None:
    """The paper's reference at t (``controller.trajectory``): (q1d, q2d, q1d', q2d', q1d'',
    q2d'') into ``out``, from the coefficients ``Trajectory.coefficients`` computes once."""
    wt = w * t
    c = math.cos(wt)
    s = math.sin(wt)
    out[0] = a1 * (1.0 - c)
    out[1] = a2 * s
    out[2] = a1w * s
    out[3] = a2w * c
    out[4] = a1ww * c
    out[5] = a2ww * s


# ------------------------------------------------------------------ the laws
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


# ------------------------------------------------------------------ the fuzzy gain
def _half(a: float, b: float) -> tuple[float, float]:
    """Area and first moment over u in [0, 1] of max(min(a, 1-u), min(b, u)).

    max(g, h) = g + h - min(g, h), and min(g, h) = min(a, b, u, 1-u) is a symmetric
    trapezoid, so all three pieces integrate in closed form.
    """
    p = 1.0 - a
    area_g = a - 0.5 * a * a
    moment_g = 0.5 * a * p * p + (1.0 / 6.0 - 0.5 * p * p + p * p * p / 3.0)
    area_h = b - 0.5 * b * b
    moment_h = b * b * b / 3.0 + 0.5 * b * (1.0 - b * b)
    c = a if a < b else b
    if c > 0.5:
        c = 0.5
    area_min = c - c * c
    return area_g + area_h - area_min, moment_g + moment_h - 0.5 * area_min


# Table 2 flattened: OUT_INDEX[j_sdot * 5 + i_s] is 0 (S), 1 (M) or 2 (B)
_S_ORDER = ("NB", "NS", "ZE", "PS", "PB")
_SDOT_ORDER = ("N", "Z", "P")
_OUT_INDEX = tuple("SMB".index(RULES[d][s]) for d in _SDOT_ORDER for s in _S_ORDER)
# per cell (its lower-left corner's index there), the output sets of its four corners' rules
_CORNERS = tuple((_OUT_INDEX[b], _OUT_INDEX[b + 1], _OUT_INDEX[b + 5], _OUT_INDEX[b + 6])
                 for b in range(9))
assert K_SETS == {"S": (0.0, 0.0, 0.5), "M": (0.0, 0.5, 1.0), "B": (0.5, 1.0, 1.0)}, \
    "kfuzz_exact's closed form assumes these output sets"


def kfuzz_exact(s_n: float, sdot_n: float) -> float:
    """Exact Mamdani min/max centroid at one normalised point, in plain floats (~3 us).

    Evenly spaced triangles: at most two sets of each input are active, so at most four
    rules fire.  The output splits at 0.5 into [S, M] and [M, B] halves of the same shape.
    The one definition of the centroid: the batch simulator compiles this function.
    """
    # the clamps as conditionals (no builtin call): the same arithmetic as min/max
    x = 1.0 if s_n > 1.0 else s_n  # a NaN stays NaN (int() refuses it, as before)
    x = ((-1.0 if x < -1.0 else x) + 1.0) * 2.0  # 0..4 over NB..PB
    y = 1.0 if sdot_n > 1.0 else sdot_n
    y = (-1.0 if y < -1.0 else y) + 1.0  # 0..2 over N..P
    i = int(x)
    if i > 3:
        i = 3
    j = int(y)
    if j > 1:
        j = 1
    fx = x - i
    fy = y - j
    s0, s1 = 1.0 - fx, fx
    d0, d1 = 1.0 - fy, fy
    r00 = s0 if s0 < d0 else d0  # the four rules' strengths, min(mu_s, mu_sdot)
    r01 = s1 if s1 < d0 else d0
    r10 = s0 if s0 < d1 else d1
    r11 = s1 if s1 < d1 else d1
    # each of the four rules raises its output set's firing level to its strength (the
    # cell's corners' output sets: ``_CORNERS``).  The levels are scalars (the batch compiles
    # this function: a list there is twice as slow); the loop costs ~12 bytecodes a call
    # more than the rules written out four times
    w0 = w1 = w2 = 0.0  # the firing levels of S, M, B
    for r, k in zip((r00, r01, r10, r11), _CORNERS[j * 5 + i]):  # noqa: B905 (numba: no strict)
        if k == 0:
            w0 = r if r > w0 else w0
        elif k == 1:
            w1 = r if r > w1 else w1
        else:
            w2 = r if r > w2 else w2
    area1, moment1 = _half(w0, w1)
    area2, moment2 = _half(w1, w2)
    area = 0.5 * (area1 + area2)
    if area <= 0.0:
        return 0.5
    return 0.25 * (moment1 + moment2 + area2) / area


def fuzzy_gain(g: Any, s: float, sdot: float) -> float:
    """kfuzz(s, s') with the input scaling gains applied (``g.inv_s``, ``g.inv_sd``: their
    inverses; a law's ``Gains``, or a ``FuzzyTuner``)."""
    if s - s != 0.0 or sdot - sdot != 0.0:  # inf or NaN (isfinite without two calls)
        return 1.0  # the most conservative gain; the node faults on non-finite input
    return kfuzz_exact(s * g.inv_s, sdot * g.inv_sd)


class FuzzyTuner:
    """kfuzz(s, s') with the input scaling gains applied; exact, so no table to build."""

    def __init__(self, scaling: FuzzyScaling = FuzzyScaling()) -> None:
        self.scaling = scaling
        self.inv_s = 1.0 / scaling.s_scale
        self.inv_sd = 1.0 / scaling.sdot_scale

    def __call__(self, s: float, sdot: float) -> float:
        return fuzzy_gain(self, s, sdot)
