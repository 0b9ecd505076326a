"""The three control laws of the paper as pure step functions over a preallocated workspace.

All act per joint on e = q_d - q with tau = tau_eq + tau_1, tau_eq from the *nominal* model:

* ``smc``:           s = e' + lam e,                 tau_1 = K sign(s)             (baseline)
* ``sm_pidfc_sign``: s = e' + lam1 e + lam2 int(e),  tau_1 = k1 sign(s) + k2 s     (Eq. 20-21)
* ``sm_pidfc_exp``:  the same with k1 exp(-alpha/|s|) sign(s)                       (Eq. 21)

with lam2 = lam1^2 / 2, k1 = N1 kfuzz, k2 = N2 kfuzz (Eq. 30) and kfuzz from the fuzzy tuner
on (s, s').  tau_eq (Eq. 23) = M^ (q_d'' + lam1 e' + lam2 e) + C^ + D^ + h^ + F^ (for SMC the
lam2 term is absent: its surface has no integral).

``step`` does no I/O, reads no clock, logs nothing and allocates no containers: it reads the
measured state and the reference, and writes torques (clamped to the actuator limits), s,
s', kfuzz and the monitors into the workspace.  s' is a first-order low-pass filtered
backward difference of s (time constant ``sdot_filter_tau``).  The integral of the PID
surface is frozen while a joint's torque saturates (conditional integration) and bounded.
The Lyapunov reaching condition s s' <= -eta |s| (Eq. 27) is checked outside a small band
|s| > ``lyapunov_band`` and its violations are counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from controller.fuzzy import FuzzyScaling, FuzzyTuner
from uwarm_common.arm_model import ArmParams, terms
from uwarm_common.config import require

LawName = Literal["smc", "sm_pidfc_sign", "sm_pidfc_exp"]
LAWS: tuple[LawName, ...] = ("smc", "sm_pidfc_sign", "sm_pidfc_exp")


@dataclass(frozen=True)
class LawParams:
    law: LawName = "sm_pidfc_exp"
    # Defaults: the documented procedure of uwarm_hil.gains (switching gain = 1.5 x the
    # model-error bound along the reference, N2 = N1 / s_scale), rounded; a test keeps
    # them in step with the procedure.
    lam: tuple[float, float] = (10.0, 10.0)  # lambda (SMC) / lambda1 (SM-PIDFC) [1/s]
    smc_gain: tuple[float, float] = (13.5, 3.5)  # K of the conventional SMC [N m]
    n1: tuple[float, float] = (13.5, 3.5)  # N1: switching gain at kfuzz = 1 [N m]
    n2: tuple[float, float] = (27.0, 7.0)  # N2: linear gain at kfuzz = 1 [N m s/rad]
    alpha: float = 0.02  # exp(-alpha/|s|) boundary [rad/s]
    fuzzy: FuzzyScaling = field(default_factory=FuzzyScaling)
    tau_max: tuple[float, float] = (50.0, 50.0)  # actuator limits [N m]
    integral_limit: float = 0.5  # |int e| bound [rad s]
    sdot_filter_tau: float = 0.005  # [s]
    eta: float = 0.0  # reaching margin of Eq. 27 [rad/s^2]
    lyapunov_band: float = 0.05  # |s| below which Eq. 27 is not checked [rad/s]

    def __post_init__(self) -> None:
        for name in ("lam", "smc_gain", "n1", "n2", "tau_max"):
            values = getattr(self, name)
            require(all(math.isfinite(v) and v >= 0 for v in values),
                    f"{name} = {list(values)}: expected finite values >= 0")
        require(all(v > 0 for v in self.lam), "lam must be > 0")
        require(all(v > 0 for v in self.tau_max), "tau_max must be > 0")
        require(self.alpha >= 0 and math.isfinite(self.alpha), "alpha must be >= 0")
        require(self.integral_limit > 0, "integral_limit must be > 0")
        require(self.sdot_filter_tau >= 0, "sdot_filter_tau must be >= 0")
        require(self.eta >= 0 and self.lyapunov_band >= 0, "eta, lyapunov_band must be >= 0")

    @property
    def lam2(self) -> tuple[float, float]:
        return (self.lam[0] ** 2 / 2.0, self.lam[1] ** 2 / 2.0)


class Workspace:
    """Everything a law step reads back or writes; sized once."""

    def __init__(self) -> None:
        self.tau = [0.0, 0.0]
        self.tau_eq = [0.0, 0.0]
        self.s = [0.0, 0.0]
        self.sdot = [0.0, 0.0]
        self.kfuzz = [0.0, 0.0]
        self.e = [0.0, 0.0]
        self.integral = [0.0, 0.0]
        self.saturated = [False, False]
        self.started = False
        self.lyapunov_checked = 0
        self.lyapunov_violations = 0
        self.non_finite = False

    def reset(self) -> None:
        """Back to the initial state, in place (the lists keep their identity)."""
        for values in (self.tau, self.tau_eq, self.s, self.sdot, self.kfuzz, self.e,
                       self.integral):
            values[0] = values[1] = 0.0
        self.saturated[0] = self.saturated[1] = False
        self.started = False
        self.lyapunov_checked = self.lyapunov_violations = 0
        self.non_finite = False


def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


class Law:
    """One configured law: parameters, nominal model and fuzzy tuner bound at configure time."""

    def __init__(self, params: LawParams, nominal: ArmParams) -> None:
        self.params = params
        self.nominal = nominal
        self.fuzzy = FuzzyTuner(params.fuzzy)
        self.kind: LawName = params.law
        self._pid = params.law != "smc"
        self._exp = params.law == "sm_pidfc_exp"
        self._lam2 = params.lam2 if self._pid else (0.0, 0.0)

    def step(self, ws: Workspace, q1: float, q2: float, qd1: float, qd2: float,
             ref: list[float], dt: float) -> list[float]:
        """One control period.  ``ref`` = (q1d, q2d, q1d', q2d', q1d'', q2d'').

        Returns ``ws.tau`` (the same list every call)."""
        p = self.params
        if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(qd1)
                and math.isfinite(qd2)):
            ws.non_finite = True
            ws.tau[0] = ws.tau[1] = 0.0
            return ws.tau
        lam, lam2 = p.lam, self._lam2
        e1, e2 = ref[0] - q1, ref[1] - q2
        ed1, ed2 = ref[2] - qd1, ref[3] - qd2
        ws.e[0], ws.e[1] = e1, e2
        # tau_eq (Eq. 23) with the nominal model evaluated at the measured state
        t = terms(q1, q2, qd1, qd2, self.nominal, "paper")
        v1 = ref[4] + lam[0] * ed1 + lam2[0] * e1
        v2 = ref[5] + lam[1] * ed2 + lam2[1] * e2
        teq1 = t.m11 * v1 + t.m12 * v2 + t.c1 + t.d1 + t.h1 + t.f1
        teq2 = t.m12 * v1 + t.m22 * v2 + t.c2 + t.d2 + t.h2 + t.f2
        ws.tau_eq[0], ws.tau_eq[1] = teq1, teq2
        beta = dt / (p.sdot_filter_tau + dt)
        for i, e, ed, teq in ((0, e1, ed1, teq1), (1, e2, ed2, teq2)):
            s = ed + lam[i] * e + lam2[i] * ws.integral[i]
            if ws.started:
                raw = (s - ws.s[i]) / dt
                sdot = ws.sdot[i] + beta * (raw - ws.sdot[i])
                if abs(s) > p.lyapunov_band:
                    ws.lyapunov_checked += 1
                    if s * sdot > -p.eta * abs(s):
                        ws.lyapunov_violations += 1
            else:
                sdot = 0.0
            ws.s[i] = s
            ws.sdot[i] = sdot
            if self._pid:
                kf = self.fuzzy(s, sdot)
                ws.kfuzz[i] = kf
                k1 = p.n1[i] * kf
                k2 = p.n2[i] * kf
                if self._exp:
                    sw = math.exp(-p.alpha / abs(s)) * _sign(s) if s != 0.0 else 0.0
                else:
                    sw = _sign(s)
                tau = teq + k1 * sw + k2 * s
            else:
                tau = teq + p.smc_gain[i] * _sign(s)
            limit = p.tau_max[i]
            if not math.isfinite(tau):
                ws.non_finite = True
                tau = 0.0
            saturated = tau > limit or tau < -limit
            ws.tau[i] = limit if tau > limit else (-limit if tau < -limit else tau)
            ws.saturated[i] = saturated
            if self._pid and not saturated:  # conditional integration (anti-windup)
                integral = ws.integral[i] + e * dt
                bound = p.integral_limit
                ws.integral[i] = bound if integral > bound else (
                    -bound if integral < -bound else integral)
        ws.started = True
        return ws.tau
