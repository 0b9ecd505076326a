"""The batch simulator's inner loop: one scenario at a time, a block of periods per call.

Per period: encoder counts (floor, optional Gaussian noise from the plant's own stream), the
alpha-beta velocity, the paper's reference, the law (the registry's own step function, via
``records.law_step``), DBC torque quantisation, frame loss, the current (constant +
Gauss-Markov), RK4 with the plant's substeps under zero-order hold (``arm_model``'s own
``arm_accelerations``).  Nothing here restates a law, the arm terms, the centroid or the
reference (``laws.steps.reference``, the node's own): the kernel is these functions and what
they call, compiled together (``compile.Kernel``), or run as they are without numba.

The loop's own state and parameters travel as 2-D float arrays, one row per scenario,
columns named by the constants below; the law's workspace, gains and the arm coefficients
as record arrays (``uwarm_hil.simulation.batch.records``); random numbers as the blocks
``uwarm_hil.simulation.batch.sim`` draws.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np

from controller.laws.steps import reference
from uwarm_common.arm_model import arm_accelerations
from uwarm_hil.simulation.batch.compile import AVAILABLE, Kernel, _jit
from uwarm_hil.simulation.batch.records import law_dispatch

__all__ = ["AVAILABLE", "box_muller", "kernel"]

# per-scenario constants of the loop (the law's are its gains)
PARAM_FIELDS = ("counts_per_rad", "rad_per_count", "ab_alpha", "ab_beta", "noise_sigma",
                "base_x", "base_y", "gm_k", "gm_g", "gm_on", "cur_on", "drop_p", "limit", "a1",
                "a2", "w", "a1w", "a2w", "a1ww", "a2ww")
(CPRAD, RADPC, AB_A, AB_B, NSIGMA, BASE_X, BASE_Y, GM_K, GM_G, GM_ON, CUR_ON, DROP_P, LIMIT,
 A1, A2, W, A1W, A2W, A1WW, A2WW) = range(len(PARAM_FIELDS))

# per-scenario state of the loop (floats; flags as 0.0 / 1.0)
STATE_FIELDS = ("x0", "x1", "x2", "x3", "pos1", "pos2", "vel1", "vel2", "vel_started", "since",
                "cmd1", "cmd2", "app1", "app2", "gm_x", "gm_y", "cx", "cy", "sum_e2_0",
                "sum_e2_1", "max_e0", "max_e1", "sat_periods")
(X0, X1, X2, X3, POS1, POS2, VEL1, VEL2, VEL_STARTED, SINCE, CMD1, CMD2, APP1, APP2, GMX, GMY,
 CX, CY, SUM_E2_0, SUM_E2_1, MAX_E0, MAX_E1, SAT) = range(len(STATE_FIELDS))

TWOPI = 2.0 * math.pi
law_step, LAW_STEP_SOURCE = law_dispatch()


def quantise(tau: float, codec: Any) -> float:
    """DBC torque quantisation: the codec's NaN -> 0, clamp, round half even (counts)."""
    if tau != tau:
        tau = 0.0
    tau = codec[2] if tau < codec[2] else (codec[3] if tau > codec[3] else tau)
    return np.rint((tau - codec[1]) / codec[0])


def clip(u: float, lim: float) -> float:
    return lim if u > lim else (-lim if u < -lim else u)


def track_error(st: Any, sum_col: int, max_col: int, e: float) -> None:
    """Sum of e^2 and max |e| (a NaN sticks) into ``st``."""
    st[sum_col] += e * e
    if abs(e) > st[max_col] or e != e:
        st[max_col] = abs(e)


def gauss_markov(x: float, k: float, g: float, z: float) -> float:
    return x + (-x * k + g * z)


def rk4(x0: float, x1: float, x2: float, x3: float, u1: float, u2: float, pk: Any,
        cylinder: bool, cx: float, cy: float, substeps: int, period: float
        ) -> tuple[float, float, float, float]:
    """The plant's RK4 over one period, ``substeps`` steps, torque held."""
    h = period / substeps
    half = 0.5 * h
    sixth = h / 6.0
    for _ in range(substeps):
        k1a, k1b = arm_accelerations(x0, x1, x2, x3, u1, u2, pk, cylinder, cx, cy)
        t0, t1, t2, t3 = x0 + half * x2, x1 + half * x3, x2 + half * k1a, x3 + half * k1b
        k2a, k2b = arm_accelerations(t0, t1, t2, t3, u1, u2, pk, cylinder, cx, cy)
        s0, s1, s2, s3 = x0 + half * t2, x1 + half * t3, x2 + half * k2a, x3 + half * k2b
        k3a, k3b = arm_accelerations(s0, s1, s2, s3, u1, u2, pk, cylinder, cx, cy)
        v0, v1, v2, v3 = x0 + h * s2, x1 + h * s3, x2 + h * k3a, x3 + h * k3b
        k4a, k4b = arm_accelerations(v0, v1, v2, v3, u1, u2, pk, cylinder, cx, cy)
        x0, x1, x2, x3 = (x0 + sixth * (x2 + 2.0 * t2 + 2.0 * s2 + v2),
                          x1 + sixth * (x3 + 2.0 * t3 + 2.0 * s3 + v3),
                          x2 + sixth * (k1a + 2.0 * k2a + 2.0 * k3a + k4a),
                          x3 + sixth * (k1b + 2.0 * k2b + 2.0 * k3b + k4b))
    return x0, x1, x2, x3


def _measure(p: Any, x0: float, x1: float, z1: float, z2: float,
             encoder: bool) -> tuple[float, float]:
    """Encoder counts (with noise z * sigma where sigma > 0) back to angles, or ideal q."""
    if not encoder:
        return x0, x1
    c1 = x0 * p[CPRAD]
    c2 = x1 * p[CPRAD]
    if p[NSIGMA] > 0.0:
        c1 = c1 + (0.0 + z1 * p[NSIGMA])
        c2 = c2 + (0.0 + z2 * p[NSIGMA])
    return math.floor(c1) * p[RADPC], math.floor(c2) * p[RADPC]


def _alpha_beta(st: Any, p: Any, qm1: float, qm2: float, period: float) -> None:
    """The velocity estimate on a received sample, ``since`` periods after the last."""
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


def _control(st: Any, p: Any, law: int, g: Any, nk: Any, ws: Any, qm1: float, qm2: float,
             ref: Any, period: float, codec: Any, encoder: bool) -> None:
    """A received sample: estimate, law, quantised command."""
    if encoder:
        _alpha_beta(st, p, qm1, qm2, period)
        qv1, qv2 = st[VEL1], st[VEL2]
    else:
        qv1, qv2 = st[X2], st[X3]
    law_step(law, g, nk, ws, qm1, qm2, qv1, qv2, ref, period)
    st[CMD1] = quantise(ws.tau[0], codec)
    st[CMD2] = quantise(ws.tau[1], codec)
    st[SINCE] = 1.0


def plant_period(st: Any, x: int, gm: int, c: int, u1: float, u2: float, lim: float,
                 on: float, gm_on: float, base_x: float, base_y: float, gm_k: float,
                 gm_g: float, z1: float, z2: float, pk: Any, cylinder: bool, substeps: int,
                 period: float) -> None:
    """The torque limit (``lim`` > 0), the current's step (constant + Gauss-Markov where
    ``on``), one period of RK4: the state in ``st[x:x + 4]`` advanced, the Gauss-Markov
    part in ``st[gm:gm + 2]``, the current in ``st[c:c + 2]``."""
    if lim > 0.0:
        u1 = clip(u1, lim)
        u2 = clip(u2, lim)
    if on != 0.0:
        if gm_on != 0.0:
            st[gm] = gauss_markov(st[gm], gm_k, gm_g, z1)
            st[gm + 1] = gauss_markov(st[gm + 1], gm_k, gm_g, z2)
        st[c] = base_x + st[gm]
        st[c + 1] = base_y + st[gm + 1]
    st[x], st[x + 1], st[x + 2], st[x + 3] = rk4(st[x], st[x + 1], st[x + 2], st[x + 3], u1,
                                                 u2, pk, cylinder, st[c], st[c + 1], substeps,
                                                 period)


def run_block(k0: int, periods: int, period: float, substeps: int, cylinder: bool,
              encoder: bool, codec: Any, law: Any, par: Any, gains: Any, plant_k: Any,
              nom_k: Any, ws_all: Any, state: Any, noise: Any, gm: Any, loss: Any,
              torque_counts: Any, q_trace: Any, record: bool, ref: Any) -> None:
    """Advance every scenario (row) by ``periods`` periods from period ``k0``, in place.

    ``noise``, ``gm``: (N, 2 * periods) Gaussian pairs; ``loss``: (N, 2 * periods)
    uniforms (feedback, torque); rows without such a stream are ignored (flags in ``par``).
    ``ref``: six floats of scratch."""
    for n in range(len(state)):
        p, st, g, ws = par[n], state[n], gains[n], ws_all[n]
        for jj in range(periods):
            k = k0 + jj
            x0, x1 = st[X0], st[X1]
            qm1, qm2 = _measure(p, x0, x1, noise[n, 2 * jj], noise[n, 2 * jj + 1], encoder)
            received = True
            torque_lost = False
            if p[DROP_P] > 0.0:
                received = not loss[n, 2 * jj] < p[DROP_P]
                torque_lost = loss[n, 2 * jj + 1] < p[DROP_P]
            reference(p[A1], p[A2], p[W], p[A1W], p[A2W], p[A1WW], p[A2WW], k * period, ref)
            if received:
                _control(st, p, law[n], g, nom_k[n], ws, qm1, qm2, ref, period, codec, encoder)
            else:
                st[SINCE] = st[SINCE] + 1.0
            if not torque_lost:
                st[APP1], st[APP2] = st[CMD1], st[CMD2]
            torque_counts[k, n, 0] = st[APP1]
            torque_counts[k, n, 1] = st[APP2]
            u1 = st[APP1] * codec[0] + codec[1]
            u2 = st[APP2] * codec[0] + codec[1]
            # metrics at t_k, on the state before the step
            track_error(st, SUM_E2_0, MAX_E0, ref[0] - x0)
            track_error(st, SUM_E2_1, MAX_E1, ref[1] - x1)
            if abs(u1) >= g.tau_max[0] or abs(u2) >= g.tau_max[1]:
                st[SAT] += 1.0
            if record:
                q_trace[k, n, 0] = x0
                q_trace[k, n, 1] = x1
            plant_period(st, X0, GMX, CX, u1, u2, p[LIMIT], p[CUR_ON], p[GM_ON], p[BASE_X],
                         p[BASE_Y], p[GM_K], p[GM_G], gm[n, 2 * jj], gm[n, 2 * jj + 1],
                         plant_k[n], cylinder, substeps, period)


@lru_cache(maxsize=1)
def kernel() -> Kernel:
    """``run_block`` compiled with the laws, the arm terms and the centroid it reaches."""
    return Kernel({"run_block": run_block}, [LAW_STEP_SOURCE])  # type: ignore[dict-item]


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
