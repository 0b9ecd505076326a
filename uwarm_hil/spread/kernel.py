"""The closed loop with the operating point's estimator, compiled: one scenario per row.

``uwarm_hil.batch`` has the alpha-beta tracker and the paper's circle only; the laws' tuned
gains (tools/fair_compare.py) hold with the model-aided observer and bias cancellation, and
the spread campaign draws references of other shapes.  This loop adds both and keeps the
rest of ``uwarm_hil.batch.jit.run_block``: encoder counts (floor, no noise), the estimator,
the reference, the law, DBC torque quantisation, current (constant + Gauss-Markov), RK4
with the plant's substeps.  No frame loss (lockstep).  Each scenario's trajectory is
``uwarm_hil.sim.simulate``'s on the HIL sensing path to the bit (tests/closed_loop/
test_spread_kernel.py), so a lockstep run of the same draw reproduces it.

The law is the batch kernel's (``jit._terms``, ``_kfuzz``, the parameter and state layout)
with one difference, the bias torque subtracted where ``controller.laws`` subtracts it:
``_joint`` below is ``jit._joint`` with that term (kept apart so the batch code stays
untouched; one source once the batch carries the bias).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uwarm_hil.batch import jit
from uwarm_hil.batch.jit import (
    ALPHA,
    BAND,
    BETA,
    BOUND,
    ETA,
    GAIN0,
    INT0,
    INV_PHI,
    INV_S,
    INV_SD,
    KCONST,
    KF0,
    KFIXED,
    LAM0,
    LAM1,
    LAM2_0,
    LAM2_1,
    LYAP_CHECKED,
    LYAP_VIOL,
    N1_0,
    N2_0,
    NON_FINITE,
    PID,
    S0,
    SAT,
    SDOT0,
    SIGN,
    STARTED,
    SWITCH,
    TMAX0,
    TMAX1,
    _accel,
    _jit,
    _kfuzz,
    _sign,
    _terms,
)
from uwarm_hil.spread.references import reference

# per-scenario constants beside the law's (jit.PARAM_FIELDS)
SIM_FIELDS = ("counts_per_rad", "rad_per_count", "base_x", "base_y", "gm_k", "gm_g", "gm_on",
              "cur_on", "limit", "shape", "r0", "r1", "r2", "r3", "r4", "model_observer",
              "bias", "ab_alpha", "ab_beta", "steady_k0")
(CPRAD, RADPC, BASE_X, BASE_Y, GM_K, GM_G, GM_ON, CUR_ON, LIMIT, SHAPE, R0, R1, R2, R3, R4,
 MODEL_OBS, BIAS, AB_A, AB_B, STEADY_K0) = range(len(SIM_FIELDS))
# per-scenario state beside the law's (jit.STATE_FIELDS)
LOOP_FIELDS = ("x0", "x1", "x2", "x3", "pos1", "pos2", "vel1", "vel2", "b1", "b2", "samples",
               "obs_started", "tau1", "tau2", "gm_x", "gm_y", "cx", "cy", "sum_e2_0",
               "sum_e2_1", "max_e0", "max_e1", "steady_max_e0", "steady_max_e1")
(X0, X1, X2, X3, POS1, POS2, VEL1, VEL2, B1, B2, SAMPLES, OBS_STARTED, TAU1, TAU2, GMX, GMY,
 CX, CY, SUM_E2_0, SUM_E2_1, MAX_E0, MAX_E1, SMAX0, SMAX1) = range(len(LOOP_FIELDS))


@_jit
def _joint(p: Any, st: Any, cnt: Any, i: int, e: float, ed: float, teq: float, bias: float,
           dt: float) -> float:
    """``jit._joint`` with ``controller.laws``' bias cancellation (``- ws.bias_torque[i]``
    before the clamp, so the conditional integration sees it)."""
    switch = int(p[SWITCH])
    lam = p[LAM0 + i]
    s_col, sdot_col, int_col, kf_col = S0 + i, SDOT0 + i, INT0 + i, KF0 + i
    pid = p[PID] != 0.0
    s = ed + lam * e + p[LAM2_0 + i] * st[int_col] if pid else ed + lam * e
    if st[STARTED] != 0.0:
        raw = (s - st[s_col]) / dt
        sdot = st[sdot_col] + p[BETA] * (raw - st[sdot_col])
        if abs(s) > p[BAND]:
            cnt[LYAP_CHECKED] += 1
            if s * sdot > -p[ETA] * abs(s):
                cnt[LYAP_VIOL] += 1
    else:
        sdot = 0.0
    st[s_col] = s
    st[sdot_col] = sdot
    if pid:
        if p[KCONST] != 0.0:
            kf = p[KFIXED]
        elif math.isfinite(s) and math.isfinite(sdot):
            kf = _kfuzz(s * p[INV_S], sdot * p[INV_SD])
        else:
            kf = 1.0
        st[kf_col] = kf
        if switch == SIGN:
            sw = _sign(s)
        else:
            sw = math.exp(-p[ALPHA] / abs(s)) * _sign(s) if s != 0.0 else 0.0
        tau = teq + p[N1_0 + i] * kf * sw + p[N2_0 + i] * kf * s - bias
    elif switch == SIGN:
        tau = teq + p[GAIN0 + i] * _sign(s) - bias
    else:
        x = s * p[INV_PHI]
        tau = teq + p[GAIN0 + i] * (1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)) - bias
    limit = p[TMAX0 + i]
    if not math.isfinite(tau):
        st[NON_FINITE] = 1.0
        tau = 0.0
    saturated = tau > limit or tau < -limit
    tau = limit if tau > limit else (-limit if tau < -limit else tau)
    if pid and not saturated:
        integral = st[int_col] + e * dt
        bound = p[BOUND]
        st[int_col] = bound if integral > bound else (-bound if integral < -bound else integral)
    return tau


@_jit
def _observe(sp: Any, lp: Any, nk: Any, sched: Any, q1: float, q2: float,
             period: float) -> None:
    """The velocity estimate's update (``ModelAidedVelocity`` / ``AlphaBetaVelocity``, one
    period since the last sample, no latency): reads the law's last torque, lp[TAU1/2]."""
    if lp[OBS_STARTED] == 0.0:
        lp[POS1], lp[POS2] = q1, q2
        lp[VEL1] = lp[VEL2] = 0.0
        lp[B1] = lp[B2] = 0.0
        lp[SAMPLES] = 0.0
        lp[OBS_STARTED] = 1.0
        return
    h = period
    if sp[MODEL_OBS] == 0.0:
        for i in range(2):
            predicted = lp[POS1 + i] + lp[VEL1 + i] * h
            residual = (q1 if i == 0 else q2) - predicted
            lp[POS1 + i] = predicted + sp[AB_A] * residual
            lp[VEL1 + i] = lp[VEL1 + i] + sp[AB_B] * residual / h
        return
    lp[SAMPLES] += 1.0
    last = sched.shape[0] - 1
    k = int(lp[SAMPLES])
    row = k if k < last else last
    k1, k2, k3 = sched[row, 0], sched[row, 1], sched[row, 2]
    a1, a2 = _accel(lp[POS1], lp[POS2], lp[VEL1], lp[VEL2], lp[TAU1], lp[TAU2], nk, False,
                    0.0, 0.0)
    for i in range(2):
        acc = (a1 if i == 0 else a2) + lp[B1 + i]
        predicted = lp[POS1 + i] + lp[VEL1 + i] * h + 0.5 * acc * h * h
        residual = (q1 if i == 0 else q2) - predicted
        lp[POS1 + i] = predicted + k1 * residual
        lp[VEL1 + i] = lp[VEL1 + i] + (acc * h + k2 * residual / h)
        lp[B1 + i] = lp[B1 + i] + k3 * residual / (h * h)


@_jit
def _law_step(p: Any, nk: Any, st: Any, cnt: Any, q1: float, q2: float, qd1: float,
              qd2: float, r: Any, bias1: float, bias2: float, dt: float) -> tuple[float, float]:
    """``jit._law_step`` with the bias torque."""
    if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(qd1)
            and math.isfinite(qd2)):
        st[NON_FINITE] = 1.0
        return 0.0, 0.0
    e1, e2 = r[0] - q1, r[1] - q2
    ed1, ed2 = r[2] - qd1, r[3] - qd2
    m11, m12, m22, c1, c2, d1, d2, h1, h2, f1, f2 = _terms(q1, q2, qd1, qd2, nk, False,
                                                          0.0, 0.0)
    v1 = r[4] + p[LAM0] * ed1 + p[LAM2_0] * e1
    v2 = r[5] + p[LAM1] * ed2 + p[LAM2_1] * e2
    teq1 = m11 * v1 + m12 * v2 + c1 + d1 + h1 + f1
    teq2 = m12 * v1 + m22 * v2 + c2 + d2 + h2 + f2
    tau1 = _joint(p, st, cnt, 0, e1, ed1, teq1, bias1, dt)
    tau2 = _joint(p, st, cnt, 1, e2, ed2, teq2, bias2, dt)
    st[STARTED] = 1.0
    return tau1, tau2


@_jit
def run_block(k0: int, periods: int, period: float, substeps: int, cylinder: bool,
              codec: Any, par: Any, sim: Any, sched: Any, plant_k: Any, nom_k: Any,
              st_all: Any, loop: Any, counts: Any, gm: Any, torque_counts: Any) -> None:
    """Advance every row by ``periods`` periods from period ``k0``, in place.  ``gm``:
    (N, 2 * periods) Gaussian pairs of the Gauss-Markov current (rows without it ignored)."""
    scale, offset, tmin, tmax = codec[0], codec[1], codec[2], codec[3]
    h = period / substeps
    half = 0.5 * h
    sixth = h / 6.0
    r = np.empty(6)
    for n in range(par.shape[0]):
        p = par[n]
        sp = sim[n]
        st = st_all[n]
        lp = loop[n]
        cnt = counts[n]
        pk = plant_k[n]
        nk = nom_k[n]
        x0, x1, x2, x3 = lp[X0], lp[X1], lp[X2], lp[X3]
        shape = int(sp[SHAPE])
        steady_k0 = int(sp[STEADY_K0])
        for jj in range(periods):
            k = k0 + jj
            t = k * period
            qm1 = math.floor(x0 * sp[CPRAD]) * sp[RADPC]
            qm2 = math.floor(x1 * sp[CPRAD]) * sp[RADPC]
            _observe(sp, lp, nk, sched, qm1, qm2, period)
            bias1 = bias2 = 0.0
            if sp[BIAS] != 0.0 and sp[MODEL_OBS] != 0.0:
                m11, m12, m22 = _terms(0.0, qm2, 0.0, 0.0, nk, False, 0.0, 0.0)[:3]
                bias1 = m11 * lp[B1] + m12 * lp[B2]
                bias2 = m12 * lp[B1] + m22 * lp[B2]
            rr = reference(shape, sp[R0:R4 + 1], t)
            for i in range(6):
                r[i] = rr[i]
            tau1, tau2 = _law_step(p, nk, st, cnt, qm1, qm2, lp[VEL1], lp[VEL2], r, bias1,
                                   bias2, period)
            lp[TAU1], lp[TAU2] = tau1, tau2  # what the observer reads next period
            if tau1 != tau1:
                tau1 = 0.0
            if tau2 != tau2:
                tau2 = 0.0
            tau1 = tmin if tau1 < tmin else (tmax if tau1 > tmax else tau1)
            tau2 = tmin if tau2 < tmin else (tmax if tau2 > tmax else tau2)
            cmd1 = np.rint((tau1 - offset) / scale)
            cmd2 = np.rint((tau2 - offset) / scale)
            torque_counts[k, n, 0] = cmd1
            torque_counts[k, n, 1] = cmd2
            u1 = cmd1 * scale + offset
            u2 = cmd2 * scale + offset
            e1 = r[0] - x0
            e2 = r[1] - x1
            lp[SUM_E2_0] += e1 * e1
            lp[SUM_E2_1] += e2 * e2
            if abs(e1) > lp[MAX_E0] or e1 != e1:
                lp[MAX_E0] = abs(e1)
            if abs(e2) > lp[MAX_E1] or e2 != e2:
                lp[MAX_E1] = abs(e2)
            if k >= steady_k0:
                if abs(e1) > lp[SMAX0] or e1 != e1:
                    lp[SMAX0] = abs(e1)
                if abs(e2) > lp[SMAX1] or e2 != e2:
                    lp[SMAX1] = abs(e2)
            if abs(u1) >= p[TMAX0] or abs(u2) >= p[TMAX1]:
                cnt[SAT] += 1
            lim = sp[LIMIT]
            if lim > 0.0:
                u1 = lim if u1 > lim else (-lim if u1 < -lim else u1)
                u2 = lim if u2 > lim else (-lim if u2 < -lim else u2)
            if sp[CUR_ON] != 0.0:
                if sp[GM_ON] != 0.0:
                    lp[GMX] += -lp[GMX] * sp[GM_K] + sp[GM_G] * gm[n, 2 * jj]
                    lp[GMY] += -lp[GMY] * sp[GM_K] + sp[GM_G] * gm[n, 2 * jj + 1]
                lp[CX] = sp[BASE_X] + lp[GMX]
                lp[CY] = sp[BASE_Y] + lp[GMY]
            cx, cy = lp[CX], lp[CY]
            for _ in range(substeps):
                k1a, k1b = _accel(x0, x1, x2, x3, u1, u2, pk, cylinder, cx, cy)
                t0, t1, t2, t3 = x0 + half * x2, x1 + half * x3, x2 + half * k1a, x3 + half * k1b
                k2a, k2b = _accel(t0, t1, t2, t3, u1, u2, pk, cylinder, cx, cy)
                s0, s1, s2, s3 = x0 + half * t2, x1 + half * t3, x2 + half * k2a, x3 + half * k2b
                k3a, k3b = _accel(s0, s1, s2, s3, u1, u2, pk, cylinder, cx, cy)
                v0, v1, v2, v3 = x0 + h * s2, x1 + h * s3, x2 + h * k3a, x3 + h * k3b
                k4a, k4b = _accel(v0, v1, v2, v3, u1, u2, pk, cylinder, cx, cy)
                x0, x1, x2, x3 = (x0 + sixth * (x2 + 2.0 * t2 + 2.0 * s2 + v2),
                                  x1 + sixth * (x3 + 2.0 * t3 + 2.0 * s3 + v3),
                                  x2 + sixth * (k1a + 2.0 * k2a + 2.0 * k3a + k4a),
                                  x3 + sixth * (k1b + 2.0 * k2b + 2.0 * k3b + k4b))
        lp[X0], lp[X1], lp[X2], lp[X3] = x0, x1, x2, x3


LAW_STATE_FIELDS = jit.STATE_FIELDS
LAW_PARAM_FIELDS = jit.PARAM_FIELDS
