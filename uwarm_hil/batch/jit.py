"""The batch simulator's inner loop compiled with numba (optional: ``pip install numba``).

The numpy path (``uwarm_hil.batch.arm`` / ``law``) pays numpy's per-call overhead for some
3,000 small array operations per control period, which caps it near 13x the scalar
simulation at N = 1024.  Here each scenario is a plain scalar loop over a block of periods,
transcribed from the scalar code (``uwarm_common.arm_model``, ``controller.laws``,
``controller.fuzzy``, ``plant_emulator``) in its operation order; numba compiles without
fast-math, and cos/sin/tanh/exp/log resolve to the same C library as CPython's ``math``, so
each scenario stays the scalar simulation's to the bit (the agreement test checks it).

State and parameters travel as 2-D float arrays, one row per scenario, columns named by the
constants below; random numbers come in as the blocks ``uwarm_hil.batch.sim`` draws.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controller.fuzzy import _OUT_INDEX

numba: Any
try:
    import numba
except ImportError:  # the numpy path is used instead
    numba = None

AVAILABLE = numba is not None

# arm coefficients: the order of uwarm_hil.batch.arm.Coefficients' array fields
COEF_FIELDS = ("l1", "l2", "l1_4", "l1_2", "l2_2", "p_a", "p_b", "p_d", "p_g1", "p_g2",
               "c_a0", "c_a2", "c_b", "c_d", "c_g1a", "c_g2", "k_drag1", "k_drag2", "kv1",
               "kv2", "kc1", "kc2", "eps")
(L1, L2, L1_4, L1_2, L2_2, P_A, P_B, P_D, P_G1, P_G2, C_A0, C_A2, C_B, C_D, C_G1A, C_G2,
 K_DRAG1, K_DRAG2, KV1, KV2, KC1, KC2, EPS) = range(len(COEF_FIELDS))

# the laws' switch functions, as the kernel knows them (``LawForm.switch``; the surface and
# the gain are the flags ``pid`` and ``kconst``): uwarm_hil.batch.law maps the registry on them
SWITCHES = ("sign", "exp", "sat")
SIGN, EXP, SAT = range(len(SWITCHES))

# per-scenario constants
PARAM_FIELDS = ("switch", "pid", "kconst", "lam0", "lam1", "lam2_0", "lam2_1", "gain0", "gain1",
                "n1_0", "n1_1", "n2_0", "n2_1", "tau_max0", "tau_max1", "alpha", "bound", "beta",
                "eta", "band", "inv_s", "inv_sd", "inv_phi", "kfixed", "counts_per_rad",
                "rad_per_count", "ab_alpha", "ab_beta", "noise_sigma", "base_x", "base_y",
                "gm_k", "gm_g", "gm_on", "cur_on", "drop_p", "limit", "a1", "a2", "w", "a1w",
                "a2w", "a1ww", "a2ww")
(SWITCH, PID, KCONST, LAM0, LAM1, LAM2_0, LAM2_1, GAIN0, GAIN1, N1_0, N1_1, N2_0, N2_1, TMAX0,
 TMAX1, ALPHA, BOUND, BETA, ETA, BAND, INV_S, INV_SD, INV_PHI, KFIXED, CPRAD, RADPC, AB_A, AB_B,
 NSIGMA, BASE_X, BASE_Y, GM_K, GM_G, GM_ON, CUR_ON, DROP_P, LIMIT, A1, A2, W, A1W, A2W, A1WW,
 A2WW) = range(len(PARAM_FIELDS))

# per-scenario state (floats; flags as 0.0 / 1.0)
STATE_FIELDS = ("x0", "x1", "x2", "x3", "pos1", "pos2", "vel1", "vel2", "vel_started", "since",
                "cmd1", "cmd2", "app1", "app2", "gm_x", "gm_y", "cx", "cy", "s0", "s1",
                "sdot0", "sdot1", "int0", "int1", "kf0", "kf1", "started", "non_finite",
                "sum_e2_0", "sum_e2_1", "max_e0", "max_e1")
(X0, X1, X2, X3, POS1, POS2, VEL1, VEL2, VEL_STARTED, SINCE, CMD1, CMD2, APP1, APP2, GMX, GMY,
 CX, CY, S0, S1, SDOT0, SDOT1, INT0, INT1, KF0, KF1, STARTED, NON_FINITE, SUM_E2_0, SUM_E2_1,
 MAX_E0, MAX_E1) = range(len(STATE_FIELDS))
COUNT_FIELDS = ("sat_periods", "lyapunov_checked", "lyapunov_violations")
SAT, LYAP_CHECKED, LYAP_VIOL = range(len(COUNT_FIELDS))

TWOPI = 2.0 * math.pi
# Table 2 flattened, frozen into the compiled code (a global tuple is a constant to numba)
_OUT = tuple(int(v) for v in _OUT_INDEX)


def _jit(fn: Any) -> Any:
    if numba is None:
        return fn
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # "no locator available": no writable cache folder (a read-only
        return numba.njit(nogil=True)(fn)  # install, no $HOME); compiled each run instead


@_jit
def _strip_drag(a: float, b: float, length: float) -> tuple[float, float]:
    if b == 0.0:
        w = a * abs(a)
        return w * length, w * 0.5 * length * length
    aa, ab, bb = a * a, a * b, b * b
    x = length
    x2 = x * x
    p_l = aa * x + ab * x2 + bb * x2 * x / 3.0
    q_l = aa * x2 / 2.0 + 2.0 * ab * x2 * x / 3.0 + bb * x2 * x2 / 4.0
    root = -a / b
    if 0.0 < root < length:
        r2 = root * root
        p_r = aa * root + ab * r2 + bb * r2 * root / 3.0
        q_r = aa * r2 / 2.0 + 2.0 * ab * r2 * root / 3.0 + bb * r2 * r2 / 4.0
        sign = 1.0 if a > 0.0 else -1.0
        return sign * (2.0 * p_r - p_l), sign * (2.0 * q_r - q_l)
    sign = 1.0 if a + b * 0.5 * length >= 0.0 else -1.0
    return sign * p_l, sign * q_l


@_jit
def _coulomb(kc: float, qd: float, eps: float) -> float:
    if eps > 0.0:
        return kc * math.tanh(qd / eps)
    if qd > 0.0:
        return kc
    if qd < 0.0:
        return -kc
    return 0.0


@_jit
def _terms(q1: float, q2: float, qd1: float, qd2: float, k: Any, cylinder: bool,
           cx: float, cy: float) -> tuple[float, float, float, float, float, float, float,
                                          float, float, float, float]:
    """``uwarm_common.arm_model._terms`` for coefficient row ``k``."""
    c2 = math.cos(q2)
    s2 = math.sin(q2)
    c1 = math.cos(q1)
    c12 = math.cos(q1 + q2)
    if not cylinder:
        m11 = k[P_A] + 2.0 * k[P_B] * c2
        m12 = k[P_D] + k[P_B] * c2
        m22 = k[P_D]
        dm11 = -2.0 * k[P_B] * s2
        dm12 = -k[P_B] * s2
        h1 = k[P_G2] * c12 + k[P_G1] * c1
        h2 = k[P_G2] * c12
    else:
        m22 = k[C_D]
        m12 = k[C_D] + 0.5 * k[C_B] * c2
        m11 = k[C_A0] + k[C_A2] * c2 * c2 + k[C_B] * c2 + k[C_D]
        dm11 = -2.0 * k[C_A2] * c2 * s2 - k[C_B] * s2
        dm12 = -0.5 * k[C_B] * s2
        h1 = k[C_G1A] * c1 + k[C_G2] * c12
        h2 = k[C_G2] * c12
    c_1 = (dm11 * qd1 + dm12 * qd2) * qd2
    c_2 = dm12 * qd1 * qd2 - 0.5 * (dm11 * qd1 * qd1 + 2.0 * dm12 * qd1 * qd2)
    if cx == 0.0 and cy == 0.0:
        d1 = k[K_DRAG1] * qd1 * abs(qd1) * k[L1_4] / 4.0
        i0, i1 = _strip_drag(k[L1] * c2 * qd1, qd1 + qd2, k[L2])
    else:
        s1 = math.sin(q1)
        s12 = math.sin(q1 + q2)
        un1 = -cx * s1 + cy * c1
        un2 = -cx * s12 + cy * c12
        d1 = k[K_DRAG1] * _strip_drag(-un1, qd1, k[L1])[1]
        i0, i1 = _strip_drag(k[L1] * c2 * qd1 - un2, qd1 + qd2, k[L2])
    d1 += k[K_DRAG2] * (k[L1] * c2 * i0 + i1)
    d2 = k[K_DRAG2] * i1
    f1 = k[KV1] * qd1 + _coulomb(k[KC1], qd1, k[EPS])
    f2 = k[KV2] * qd2 + _coulomb(k[KC2], qd2, k[EPS])
    return m11, m12, m22, c_1, c_2, d1, d2, h1, h2, f1, f2


@_jit
def _accel(q1: float, q2: float, qd1: float, qd2: float, tau1: float, tau2: float, k: Any,
           cylinder: bool, cx: float, cy: float) -> tuple[float, float]:
    m11, m12, m22, c1, c2, d1, d2, h1, h2, f1, f2 = _terms(q1, q2, qd1, qd2, k, cylinder,
                                                          cx, cy)
    r1 = tau1 - c1 - d1 - h1 - f1
    r2 = tau2 - c2 - d2 - h2 - f2
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@_jit
def _half(a: float, b: float) -> tuple[float, float]:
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


@_jit
def _kfuzz(s_n: float, sdot_n: float) -> float:
    """``controller.fuzzy.kfuzz_exact``."""
    x = (min(max(s_n, -1.0), 1.0) + 1.0) * 2.0
    y = min(max(sdot_n, -1.0), 1.0) + 1.0
    i = min(int(x), 3)
    j = min(int(y), 1)
    fx = x - i
    fy = y - j
    w0 = w1 = w2 = 0.0
    for dj in range(2):
        md = fy if dj else 1.0 - fy
        base = (j + dj) * 5 + i
        for di in range(2):
            ms = fx if di else 1.0 - fx
            strength = ms if ms < md else md
            out = _OUT[base + di]
            if out == 0:
                if strength > w0:
                    w0 = strength
            elif out == 1:
                if strength > w1:
                    w1 = strength
            elif strength > w2:
                w2 = strength
    area1, moment1 = _half(w0, w1)
    area2, moment2 = _half(w1, w2)
    area = 0.5 * (area1 + area2)
    if area <= 0.0:
        return 0.5
    return 0.25 * (moment1 + moment2 + area2) / area


@_jit
def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@_jit
def _joint(p: Any, st: Any, cnt: Any, i: int, e: float, ed: float, teq: float,
           dt: float) -> float:
    """One joint of ``controller.laws``' step (surface, Eq. 27 check, tuner, switch, clamp,
    conditional integration); returns the clamped torque."""
    switch = int(p[SWITCH])
    lam = p[LAM0 + i]
    s_col, sdot_col, int_col, kf_col = S0 + i, SDOT0 + i, INT0 + i, KF0 + i
    pid = p[PID] != 0.0  # a PID surface (with its integral)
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
        tau = teq + p[N1_0 + i] * kf * sw + p[N2_0 + i] * kf * s
    elif switch == SIGN:
        tau = teq + p[GAIN0 + i] * _sign(s)
    else:
        x = s * p[INV_PHI]
        tau = teq + p[GAIN0 + i] * (1.0 if x > 1.0 else (-1.0 if x < -1.0 else x))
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
def _law_step(p: Any, nk: Any, st: Any, cnt: Any, q1: float, q2: float, qd1: float,
              qd2: float, r0: float, r1: float, r2: float, r3: float, r4: float, r5: float,
              dt: float) -> tuple[float, float]:
    if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(qd1)
            and math.isfinite(qd2)):
        st[NON_FINITE] = 1.0
        return 0.0, 0.0
    lam0, lam1 = p[LAM0], p[LAM1]
    l20, l21 = p[LAM2_0], p[LAM2_1]  # 0 without a PID surface
    e1, e2 = r0 - q1, r1 - q2
    ed1, ed2 = r2 - qd1, r3 - qd2
    m11, m12, m22, c1, c2, d1, d2, h1, h2, f1, f2 = _terms(q1, q2, qd1, qd2, nk, False,
                                                          0.0, 0.0)
    v1 = r4 + lam0 * ed1 + l20 * e1
    v2 = r5 + lam1 * ed2 + l21 * e2
    teq1 = m11 * v1 + m12 * v2 + c1 + d1 + h1 + f1
    teq2 = m12 * v1 + m22 * v2 + c2 + d2 + h2 + f2
    tau1 = _joint(p, st, cnt, 0, e1, ed1, teq1, dt)
    tau2 = _joint(p, st, cnt, 1, e2, ed2, teq2, dt)
    st[STARTED] = 1.0
    return tau1, tau2


@_jit
def run_block(k0: int, periods: int, period: float, substeps: int, cylinder: bool,
              encoder: bool, torque_codec: Any, par: Any, plant_k: Any, nom_k: Any,
              state: Any, counts: Any, noise: Any, gm: Any, loss: Any, torque_counts: Any,
              q_trace: Any, record: bool) -> None:
    """Advance every scenario (row) by ``periods`` periods from period ``k0``, in place.

    ``noise``, ``gm``: (N, 2 * periods) Gaussian pairs; ``loss``: (N, 2 * periods)
    uniforms (feedback, torque); rows without such a stream are ignored (flags in ``par``).
    """
    scale, offset, tmin, tmax = (torque_codec[0], torque_codec[1], torque_codec[2],
                                 torque_codec[3])
    h = period / substeps
    half = 0.5 * h
    sixth = h / 6.0
    for n in range(state.shape[0]):
        p = par[n]
        st = state[n]
        cnt = counts[n]
        pk = plant_k[n]
        nk = nom_k[n]
        x0, x1, x2, x3 = st[X0], st[X1], st[X2], st[X3]
        lossy = p[DROP_P] > 0.0
        for jj in range(periods):
            k = k0 + jj
            t = k * period
            if encoder:
                c1 = x0 * p[CPRAD]
                c2 = x1 * p[CPRAD]
                if p[NSIGMA] > 0.0:
                    c1 = c1 + (0.0 + noise[n, 2 * jj] * p[NSIGMA])
                    c2 = c2 + (0.0 + noise[n, 2 * jj + 1] * p[NSIGMA])
                qm1 = math.floor(c1) * p[RADPC]
                qm2 = math.floor(c2) * p[RADPC]
            else:
                qm1, qm2 = x0, x1
            received = True
            torque_lost = False
            if lossy:
                received = not loss[n, 2 * jj] < p[DROP_P]
                torque_lost = loss[n, 2 * jj + 1] < p[DROP_P]
            wt = p[W] * t
            cw = math.cos(wt)
            sw = math.sin(wt)
            r0 = p[A1] * (1.0 - cw)
            r1 = p[A2] * sw
            if received:
                if encoder:
                    if st[VEL_STARTED] != 0.0:
                        dt_v = period * st[SINCE]
                        pred1 = st[POS1] + st[VEL1] * dt_v
                        pred2 = st[POS2] + st[VEL2] * dt_v
                        res1 = qm1 - pred1
                        res2 = qm2 - pred2
                        st[POS1] = pred1 + p[AB_A] * res1
                        st[POS2] = pred2 + p[AB_A] * res2
                        st[VEL1] = st[VEL1] + p[AB_B] * res1 / dt_v
                        st[VEL2] = st[VEL2] + p[AB_B] * res2 / dt_v
                    else:
                        st[POS1], st[POS2] = qm1, qm2
                        st[VEL1] = st[VEL2] = 0.0
                        st[VEL_STARTED] = 1.0
                    qv1, qv2 = st[VEL1], st[VEL2]
                else:
                    qv1, qv2 = x2, x3
                tau1, tau2 = _law_step(p, nk, st, cnt, qm1, qm2, qv1, qv2, r0, r1,
                                       p[A1W] * sw, p[A2W] * cw, p[A1WW] * cw, p[A2WW] * sw,
                                       period)
                # DBC torque quantisation (the codec's NaN -> 0, clamp, round half even)
                if tau1 != tau1:
                    tau1 = 0.0
                if tau2 != tau2:
                    tau2 = 0.0
                tau1 = tmin if tau1 < tmin else (tmax if tau1 > tmax else tau1)
                tau2 = tmin if tau2 < tmin else (tmax if tau2 > tmax else tau2)
                st[CMD1] = np.rint((tau1 - offset) / scale)
                st[CMD2] = np.rint((tau2 - offset) / scale)
                st[SINCE] = 1.0
            else:
                st[SINCE] = st[SINCE] + 1.0
            if not torque_lost:
                st[APP1], st[APP2] = st[CMD1], st[CMD2]
            torque_counts[k, n, 0] = st[APP1]
            torque_counts[k, n, 1] = st[APP2]
            u1 = st[APP1] * scale + offset
            u2 = st[APP2] * scale + offset
            # metrics at t_k, on the state before the step
            e1 = r0 - x0
            e2 = r1 - x1
            st[SUM_E2_0] += e1 * e1
            st[SUM_E2_1] += e2 * e2
            if abs(e1) > st[MAX_E0] or e1 != e1:
                st[MAX_E0] = abs(e1)
            if abs(e2) > st[MAX_E1] or e2 != e2:
                st[MAX_E1] = abs(e2)
            if abs(u1) >= p[TMAX0] or abs(u2) >= p[TMAX1]:
                cnt[SAT] += 1
            if record:
                q_trace[k, n, 0] = x0
                q_trace[k, n, 1] = x1
            # plant
            lim = p[LIMIT]
            if lim > 0.0:
                u1 = lim if u1 > lim else (-lim if u1 < -lim else u1)
                u2 = lim if u2 > lim else (-lim if u2 < -lim else u2)
            if p[CUR_ON] != 0.0:
                if p[GM_ON] != 0.0:
                    st[GMX] += -st[GMX] * p[GM_K] + p[GM_G] * gm[n, 2 * jj]
                    st[GMY] += -st[GMY] * p[GM_K] + p[GM_G] * gm[n, 2 * jj + 1]
                st[CX] = p[BASE_X] + st[GMX]
                st[CY] = p[BASE_Y] + st[GMY]
            cx, cy = st[CX], st[CY]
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
        st[X0], st[X1], st[X2], st[X3] = x0, x1, x2, x3


@_jit
def box_muller(u: Any) -> Any:
    """``random.gauss(0, 1)`` pairs from its uniforms: u[2i] angle, u[2i+1] radius
    (CPython's order: cos part first, the sin part the next call's)."""
    out = np.empty(u.size)
    for i in range(0, u.size - 1, 2):
        x2pi = u[i] * TWOPI
        g2rad = math.sqrt(-2.0 * math.log(1.0 - u[i + 1]))
        out[i] = math.cos(x2pi) * g2rad
        out[i + 1] = math.sin(x2pi) * g2rad
    return out
