"""``controller.laws.Law.step`` and the fuzzy tuner over a scenario axis.

Each scenario has its own law (any registered law whose ``LawForm`` the batch computes:
``BATCH_LAWS``, derived from the registry, never listed here), gains and nominal model; all
forms are evaluated for every element and the result chosen by masks, in the scalar step's
operation order (see ``uwarm_hil.batch.arm``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from controller.fuzzy import _OUT_INDEX
from controller.laws import LawForm, LawParams, registry
from uwarm_common.arm_model import ArmParams
from uwarm_hil.batch.arm import Array, Coefficients, exact_map, terms
from uwarm_hil.batch.jit import SWITCHES


def computes(form: LawForm) -> bool:
    """The forms the batch computes: a PD surface with the SMC gain and a sign or sat
    switch; a PID surface with the fuzzy or a constant kfuzz and a sign or exp switch."""
    if form.surface == "pd":
        return form.gain == "smc" and form.switch in ("sign", "sat")
    return (form.surface == "pid" and form.gain in ("fuzzy", "constant")
            and form.switch in ("sign", "exp"))


FORMS = {name: e.form for name, e in registry().items() if computes(e.form)}
BATCH_LAWS = tuple(FORMS)  # the registry's laws that the batch computes (today: all)
OUT_INDEX = np.array(_OUT_INDEX, dtype=np.intp)


def _half(a: Array, b: Array) -> tuple[Array, Array]:
    """``controller.fuzzy._half`` element-wise."""
    p = 1.0 - a
    area_g = a - 0.5 * a * a
    moment_g = 0.5 * a * p * p + (1.0 / 6.0 - 0.5 * p * p + p * p * p / 3.0)
    area_h = b - 0.5 * b * b
    moment_h = b * b * b / 3.0 + 0.5 * b * (1.0 - b * b)
    c = np.minimum(np.minimum(a, b), 0.5)
    area_min = c - c * c
    return area_g + area_h - area_min, moment_g + moment_h - 0.5 * area_min


def kfuzz_exact(s_n: Array, sdot_n: Array) -> Array:
    """``controller.fuzzy.kfuzz_exact`` element-wise (finite inputs)."""
    x = (np.clip(s_n, -1.0, 1.0) + 1.0) * 2.0
    y = np.clip(sdot_n, -1.0, 1.0) + 1.0
    i = np.minimum(x.astype(np.intp), 3)
    j = np.minimum(y.astype(np.intp), 1)
    fx = x - i
    fy = y - j
    mu_s = (1.0 - fx, fx)
    mu_d = (1.0 - fy, fy)
    w = np.zeros((3, x.size))
    for dj in (0, 1):
        base = (j + dj) * 5 + i
        for di in (0, 1):
            strength = np.minimum(mu_s[di], mu_d[dj])
            k = OUT_INDEX[base + di]
            for out in range(3):
                np.maximum(w[out], np.where(k == out, strength, 0.0), out=w[out])
    area1, moment1 = _half(w[0], w[1])
    area2, moment2 = _half(w[1], w[2])
    area = 0.5 * (area1 + area2)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = 0.25 * (moment1 + moment2 + area2) / area
    return np.where(area <= 0.0, 0.5, z)


def _pair(values: Sequence[tuple[float, float]]) -> tuple[Array, Array]:
    a = np.array(values, dtype=float)
    return a[:, 0].copy(), a[:, 1].copy()


class BatchLaw:
    """N configured laws and their workspaces (the state a scalar ``Workspace`` holds)."""

    def __init__(self, params: Sequence[LawParams], nominal: Sequence[ArmParams],
                 dt: float) -> None:
        n = len(params)
        self.n = n
        self.dt = dt
        self.coef = Coefficients.of(nominal)
        unknown = sorted({p.law for p in params} - set(FORMS))
        if unknown:
            raise ValueError(f"the batch simulator has no law {unknown[0]!r} (its form is not "
                             f"one it computes)")
        forms = [FORMS[p.law] for p in params]
        self.switch = np.array([SWITCHES.index(f.switch) for f in forms], dtype=float)
        self.pid = np.array([f.surface == "pid" for f in forms])
        self.exp = np.array([f.switch == "exp" for f in forms])
        self.fixed = np.array([f.gain == "constant" for f in forms])
        self.boundary = np.array([f.switch == "sat" for f in forms])
        self.any_boundary = bool(self.boundary.any())
        self.exp_idx = np.flatnonzero(self.exp)
        self.any_pid = bool(self.pid.any())
        self.lam = _pair([p.lam for p in params])
        self.lam2 = _pair([p.lam2 if f.surface == "pid" else (0.0, 0.0)
                           for p, f in zip(params, forms, strict=True)])
        self.smc_gain = _pair([p.smc_gain for p in params])
        self.n1 = _pair([p.n1 for p in params])
        self.n2 = _pair([p.n2 for p in params])
        self.tau_max = _pair([p.tau_max for p in params])
        self.alpha = np.array([p.alpha for p in params])
        self.bound = np.array([p.integral_limit for p in params])
        self.beta = np.array([dt / (p.sdot_filter_tau + dt) for p in params])
        self.eta = np.array([p.eta for p in params])
        self.band = np.array([p.lyapunov_band for p in params])
        self.inv_s = np.array([1.0 / p.fuzzy.s_scale for p in params])
        self.inv_sd = np.array([1.0 / p.fuzzy.sdot_scale for p in params])
        self.inv_phi = np.array([1.0 / p.phi for p in params])
        self.kfixed = np.array([p.kfuzz_fixed for p in params])
        z = np.zeros
        self.s = (z(n), z(n))
        self.sdot = (z(n), z(n))
        self.integral = (z(n), z(n))
        self.tau_eq = (z(n), z(n))
        self.kfuzz = (z(n), z(n))
        self.saturated = (np.zeros(n, bool), np.zeros(n, bool))
        self.started = np.zeros(n, bool)
        self.lyapunov_checked = np.zeros(n, dtype=np.int64)
        self.lyapunov_violations = np.zeros(n, dtype=np.int64)
        self.non_finite = np.zeros(n, bool)

    def _switch(self, s: Array) -> Array:
        """exp(-alpha/|s|) sign(s) (0 at s = 0) where the law is exp, else sign(s)."""
        sw = np.sign(s)
        idx = self.exp_idx
        if idx.size:
            se = s[idx]
            with np.errstate(divide="ignore", invalid="ignore"):
                arg = -self.alpha[idx] / np.abs(se)
            e = exact_map(math.exp, arg) * np.sign(se)
            sw[idx] = np.where(se != 0.0, e, 0.0)
        return sw

    def _smc(self, i: int, s: Array, teq: Array) -> Array:
        """tau_eq + K sign(s), or K sat(s / phi) where the law is smc_boundary."""
        sw = np.sign(s)
        if self.any_boundary:
            sw = np.where(self.boundary, np.clip(s * self.inv_phi, -1.0, 1.0), sw)
        return teq + self.smc_gain[i] * sw

    def step(self, q1: Array, q2: Array, qd1: Array, qd2: Array, ref: Sequence[Array],
             active: Array | None = None) -> tuple[Array, Array]:
        """One period for every scenario (or only where ``active``; the rest keep state).

        Returns the clamped torques (tau1, tau2)."""
        dt = self.dt
        finite = np.isfinite(q1) & np.isfinite(q2) & np.isfinite(qd1) & np.isfinite(qd2)
        lam, lam2 = self.lam, self.lam2
        e1, e2 = ref[0] - q1, ref[1] - q2
        ed1, ed2 = ref[2] - qd1, ref[3] - qd2
        t = terms(q1, q2, qd1, qd2, self.coef, "paper")
        v1 = ref[4] + lam[0] * ed1 + lam2[0] * e1
        v2 = ref[5] + lam[1] * ed2 + lam2[1] * e2
        teq1 = t.m11 * v1 + t.m12 * v2 + t.c1 + t.d1 + t.h1 + t.f1
        teq2 = t.m12 * v1 + t.m22 * v2 + t.c2 + t.d2 + t.h2 + t.f2
        use = finite if active is None else finite & active
        taus = []
        new_s, new_sdot, new_int, new_kf, new_sat = [], [], [], [], []
        for i, e, ed, teq in ((0, e1, ed1, teq1), (1, e2, ed2, teq2)):
            s = ed + lam[i] * e + lam2[i] * self.integral[i]
            raw = (s - self.s[i]) / dt
            sdot = np.where(self.started, self.sdot[i] + self.beta * (raw - self.sdot[i]), 0.0)
            checked = use & self.started & (np.abs(s) > self.band)
            self.lyapunov_checked += checked
            self.lyapunov_violations += checked & (s * sdot > -self.eta * np.abs(s))
            if self.any_pid:
                fin = np.isfinite(s) & np.isfinite(sdot)
                with np.errstate(invalid="ignore"):
                    kf = np.where(fin, kfuzz_exact(np.where(fin, s * self.inv_s, 0.0),
                                                   np.where(fin, sdot * self.inv_sd, 0.0)),
                                  1.0)
                kf = np.where(self.fixed, self.kfixed, kf)
                kf = np.where(self.pid, kf, self.kfuzz[i])
                k1 = self.n1[i] * kf
                k2 = self.n2[i] * kf
                tau_pid = teq + k1 * self._switch(s) + k2 * s
                tau = np.where(self.pid, tau_pid, self._smc(i, s, teq))
            else:
                kf = self.kfuzz[i]
                tau = self._smc(i, s, teq)
            limit = self.tau_max[i]
            bad = ~np.isfinite(tau)
            self.non_finite |= use & bad
            tau = np.where(bad, 0.0, tau)
            saturated = (tau > limit) | (tau < -limit)
            tau = np.clip(tau, -limit, limit)
            integral = np.clip(self.integral[i] + e * dt, -self.bound, self.bound)
            integral = np.where(self.pid & ~saturated, integral, self.integral[i])
            taus.append(np.where(finite, tau, 0.0))
            new_s.append(s)
            new_sdot.append(sdot)
            new_int.append(integral)
            new_kf.append(kf)
            new_sat.append(saturated)
        self.non_finite |= ~finite if active is None else active & ~finite
        self._commit(use, new_s, new_sdot, new_int, new_kf, new_sat, (teq1, teq2))
        self.started = self.started | use
        return taus[0], taus[1]

    def _commit(self, use: Array, s: list[Array], sdot: list[Array], integral: list[Array],
                kf: list[Array], sat: list[Array], teq: tuple[Array, Array]) -> None:
        """Write the new state where ``use``; elsewhere the scalar step would not have run."""
        def keep(new: list[Array] | tuple[Array, Array], old: tuple[Array, Array]
                 ) -> tuple[Array, Array]:
            return (np.where(use, new[0], old[0]), np.where(use, new[1], old[1]))

        self.s = keep(s, self.s)
        self.sdot = keep(sdot, self.sdot)
        self.integral = keep(integral, self.integral)
        self.kfuzz = keep(kf, self.kfuzz)
        self.saturated = keep(sat, self.saturated)
        self.tau_eq = keep(teq, self.tau_eq)
