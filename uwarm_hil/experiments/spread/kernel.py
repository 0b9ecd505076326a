"""The closed loop with the operating point's estimator, compiled: one scenario per row.

``uwarm_hil.simulation.batch`` has the alpha-beta tracker and the paper's circle only; the laws'
tuned gains (tools/fair_compare.py) hold with the model-aided observer and bias cancellation,
and the spread campaign draws references of other shapes.  This loop adds both and shares the
rest with ``uwarm_hil.simulation.batch.jit``: the law (the registry's own steps, ``law_step``),
DBC torque quantisation, the current, RK4 with the plant's substeps.  Encoder counts (floor, no
noise); no frame loss (lockstep).  Each scenario's trajectory is
``uwarm_hil.simulation.closed_loop.simulate``'s on the HIL sensing path to the bit
(tests/closed_loop/test_spread_kernel.py), so a lockstep run of the same draw reproduces it.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

from uwarm_common.arm_model import arm_accelerations, arm_terms
from uwarm_hil.experiments.spread.references import shape_reference
from uwarm_hil.simulation.batch.compile import Kernel
from uwarm_hil.simulation.batch.jit import (
    LAW_STEP_SOURCE,
    law_step,
    plant_period,
    quantise,
    track_error,
)

# per-scenario constants of the loop (the law's are its gains)
SIM_FIELDS = ("counts_per_rad", "rad_per_count", "base_x", "base_y", "gm_k", "gm_g", "gm_on",
              "cur_on", "limit", "shape", "r0", "r1", "r2", "r3", "r4", "model_observer",
              "bias", "ab_alpha", "ab_beta", "steady_k0")
(CPRAD, RADPC, BASE_X, BASE_Y, GM_K, GM_G, GM_ON, CUR_ON, LIMIT, SHAPE, R0, R1, R2, R3, R4,
 MODEL_OBS, BIAS, AB_A, AB_B, STEADY_K0) = range(len(SIM_FIELDS))
# per-scenario state of the loop (the law's is its workspace)
LOOP_FIELDS = ("x0", "x1", "x2", "x3", "pos1", "pos2", "vel1", "vel2", "b1", "b2", "samples",
               "obs_started", "tau1", "tau2", "gm_x", "gm_y", "cx", "cy", "sum_e2_0",
               "sum_e2_1", "max_e0", "max_e1", "steady_max_e0", "steady_max_e1", "sat_periods")
(X0, X1, X2, X3, POS1, POS2, VEL1, VEL2, B1, B2, SAMPLES, OBS_STARTED, TAU1, TAU2, GMX, GMY,
 CX, CY, SUM_E2_0, SUM_E2_1, MAX_E0, MAX_E1, SMAX0, SMAX1, SAT) = range(len(LOOP_FIELDS))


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
    a1, a2 = arm_accelerations(lp[POS1], lp[POS2], lp[VEL1], lp[VEL2], lp[TAU1], lp[TAU2], nk,
                               False, 0.0, 0.0)
    for i in range(2):
        acc = (a1 if i == 0 else a2) + lp[B1 + i]
        predicted = lp[POS1 + i] + lp[VEL1 + i] * h + 0.5 * acc * h * h
        residual = (q1 if i == 0 else q2) - predicted
        lp[POS1 + i] = predicted + k1 * residual
        lp[VEL1 + i] = lp[VEL1 + i] + (acc * h + k2 * residual / h)
        lp[B1 + i] = lp[B1 + i] + k3 * residual / (h * h)


def _control(sp: Any, lp: Any, law: int, g: Any, nk: Any, ws: Any, sched: Any, t: float,
             ref: Any, period: float) -> None:
    """Sample, estimate, bias torque (M^ b, as ``ControllerCore``), reference, law."""
    qm1 = math.floor(lp[X0] * sp[CPRAD]) * sp[RADPC]
    qm2 = math.floor(lp[X1] * sp[CPRAD]) * sp[RADPC]
    _observe(sp, lp, nk, sched, qm1, qm2, period)
    ws.bias_torque[0] = ws.bias_torque[1] = 0.0
    if sp[BIAS] != 0.0 and sp[MODEL_OBS] != 0.0:
        m11, m12, m22 = arm_terms(0.0, qm2, 0.0, 0.0, nk, False, 0.0, 0.0)[:3]
        ws.bias_torque[0] = m11 * lp[B1] + m12 * lp[B2]
        ws.bias_torque[1] = m12 * lp[B1] + m22 * lp[B2]
    rr = shape_reference(int(sp[SHAPE]), sp[R0:R4 + 1], t)
    for i in range(6):
        ref[i] = rr[i]
    law_step(law, g, nk, ws, qm1, qm2, lp[VEL1], lp[VEL2], ref, period)
    lp[TAU1], lp[TAU2] = ws.tau[0], ws.tau[1]  # what the observer reads next period


def _record(sp: Any, lp: Any, g: Any, k: int, e1: float, e2: float, u1: float,
            u2: float) -> None:
    """The period's metrics, at t_k on the state before the step."""
    track_error(lp, SUM_E2_0, MAX_E0, e1)
    track_error(lp, SUM_E2_1, MAX_E1, e2)
    if k >= int(sp[STEADY_K0]):
        if abs(e1) > lp[SMAX0] or e1 != e1:
            lp[SMAX0] = abs(e1)
        if abs(e2) > lp[SMAX1] or e2 != e2:
            lp[SMAX1] = abs(e2)
    if abs(u1) >= g.tau_max[0] or abs(u2) >= g.tau_max[1]:
        lp[SAT] += 1.0


def run_block(k0: int, periods: int, period: float, substeps: int, cylinder: bool,
              codec: Any, law: Any, gains: Any, sim: Any, sched: Any, plant_k: Any,
              nom_k: Any, ws_all: Any, loop: Any, gm: Any, torque_counts: Any,
              ref: Any) -> None:
    """Advance every row by ``periods`` periods from period ``k0``, in place.  ``gm``:
    (N, 2 * periods) Gaussian pairs of the Gauss-Markov current (rows without it ignored);
    ``ref``: six floats of scratch."""
    for n in range(len(loop)):
        sp, lp, g, ws = sim[n], loop[n], gains[n], ws_all[n]
        for jj in range(periods):
            k = k0 + jj
            _control(sp, lp, law[n], g, nom_k[n], ws, sched, k * period, ref, period)
            cmd1 = quantise(ws.tau[0], codec)
            cmd2 = quantise(ws.tau[1], codec)
            torque_counts[k, n, 0] = cmd1
            torque_counts[k, n, 1] = cmd2
            u1 = cmd1 * codec[0] + codec[1]
            u2 = cmd2 * codec[0] + codec[1]
            _record(sp, lp, g, k, ref[0] - lp[X0], ref[1] - lp[X1], u1, u2)
            plant_period(lp, X0, GMX, CX, u1, u2, sp[LIMIT], sp[CUR_ON], sp[GM_ON],
                         sp[BASE_X], sp[BASE_Y], sp[GM_K], sp[GM_G], gm[n, 2 * jj],
                         gm[n, 2 * jj + 1], plant_k[n], cylinder, substeps, period)


@lru_cache(maxsize=1)
def kernel() -> Kernel:
    """``run_block`` compiled with the laws, the arm terms and the centroid it reaches."""
    return Kernel({"run_block": run_block}, [LAW_STEP_SOURCE])  # type: ignore[dict-item]
