"""Scenarios through the compiled loop (``kernel``), and the same scenario the ordinary way.

A scenario is what ``uwarm_hil.simulation.closed_loop.simulate`` takes on the HIL sensing path
(encoder counts, the controller's estimator, torques quantised as on the bus, no frame loss): a
``ControllerConfig`` (its trajectory a ``Trajectory`` or a ``ShapedTrajectory``) and a
``PlantConfig``.  ``simulate_spread`` runs many; the rows are grouped by what the compiled loop
takes once per call (plant structure, substeps, estimator schedule) and come back in order.
Metrics as ``uwarm_hil.simulation.metrics`` defines them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from controller.config import ControllerConfig
from controller.core import ModelAidedVelocity
from controller.trajectory import Trajectory
from plant_emulator.physics.arm import PlantConfig
from uwarm_common.arm_model import ArmParams
from uwarm_hil.experiments.spread import kernel as K
from uwarm_hil.experiments.spread.references import (
    CIRCLE,
    N_PARAMS,
    ShapedTrajectory,
    reference_table,
)
from uwarm_hil.simulation.batch import jit
from uwarm_hil.simulation.batch import records as R
from uwarm_hil.simulation.batch.sim import BLOCK, _torque_codec
from uwarm_hil.simulation.batch.streams import GaussStream
from uwarm_hil.simulation.closed_loop import SimResult, simulate
from uwarm_hil.simulation.metrics import motion_rms, steady_start, torque_metrics

COUNTS_PER_REV = 1 << 20


@dataclass(frozen=True)
class Scenario:
    ctrl: ControllerConfig
    plant: PlantConfig

    def simulate(self, duration: float) -> SimResult:
        """The ordinary scalar simulation (= a lockstep run's plant trajectory)."""
        return simulate(self.ctrl, self.plant, duration, "encoder", True, None, COUNTS_PER_REV)


def shape_of(tr: Trajectory) -> tuple[int, tuple[float, ...]]:
    if isinstance(tr, ShapedTrajectory):
        return tr.shape, tr.params
    return CIRCLE, (tr.amplitude1, tr.amplitude2, tr.period, 0.0, 0.0)


def observer_schedule(c: ControllerConfig) -> np.ndarray:
    """The model observer's gain table, (len, 3), as ``ModelAidedVelocity`` builds it."""
    return _schedule(c.velocity_bandwidth_hz, c.period, c.velocity_start_bandwidth_hz,
                     c.velocity_start_s)


@lru_cache(maxsize=8)
def _schedule(bandwidth_hz: float, period: float, start_hz: float, start_s: float
              ) -> np.ndarray:
    """Built once per setting: 1,000 pole placements take ~0.3 s of CPU."""
    obs = ModelAidedVelocity(ArmParams(), bandwidth_hz, period, [0.0, 0.0], start_hz, start_s)
    table = np.array(obs.schedule, dtype=float)
    table.flags.writeable = False
    return table


def _group_key(s: Scenario) -> tuple[Any, ...]:
    c = s.ctrl
    return (s.plant.model, s.plant.substeps, c.rate_hz, c.velocity_estimator,
            c.velocity_bandwidth_hz, c.velocity_start_bandwidth_hz, c.velocity_start_s)


def simulate_spread(scenarios: Sequence[Scenario], duration: float) -> list[dict[str, Any]]:
    """Each scenario's metrics, in order."""
    if not jit.AVAILABLE:
        raise RuntimeError("the spread kernel needs numba: pip install -e '.[fast]'")
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, s in enumerate(scenarios):
        groups.setdefault(_group_key(s), []).append(i)
    out: list[dict[str, Any]] = [{} for _ in scenarios]
    for rows in groups.values():
        for i, m in zip(rows, _run_group([scenarios[i] for i in rows], duration), strict=True):
            out[i] = m
    return out


def _sim_params(scenarios: Sequence[Scenario], period: float) -> np.ndarray:
    rows = []
    k0 = steady_start(1 << 62, period)
    for s in scenarios:
        c, p = s.ctrl, s.plant
        cur = p.current
        a = math.radians(cur.direction_deg)
        shape, rp = shape_of(c.trajectory)
        r = math.exp(-2.0 * math.pi * c.velocity_bandwidth_hz * period)
        row = {"counts_per_rad": COUNTS_PER_REV / (2.0 * math.pi),
               "rad_per_count": 2.0 * math.pi / COUNTS_PER_REV,
               "base_x": cur.speed * math.cos(a), "base_y": cur.speed * math.sin(a),
               "gm_k": period / cur.gm_tau,
               "gm_g": cur.gm_sigma * math.sqrt(2.0 * (period / cur.gm_tau)),
               "gm_on": float(cur.gm_sigma > 0), "cur_on": float(cur.active),
               "limit": p.torque_limit, "shape": float(shape),
               **{f"r{i}": rp[i] for i in range(N_PARAMS)},
               "model_observer": float(c.velocity_estimator == "model"),
               "bias": float(c.compensate_bias), "ab_alpha": 1.0 - r * r,
               "ab_beta": (1.0 - r) ** 2, "steady_k0": float(k0 if k0 is not None else 0)}
        rows.append([row[f] for f in K.SIM_FIELDS])
    return np.ascontiguousarray(np.array(rows, dtype=float))


def _run_group(scenarios: Sequence[Scenario], duration: float) -> list[dict[str, Any]]:
    n = len(scenarios)
    first = scenarios[0]
    period = first.ctrl.period
    if any(abs(s.plant.rate_hz - s.ctrl.rate_hz) > 1e-9 for s in scenarios):
        raise ValueError("controller and plant rates must match in simulation")
    if any(s.plant.encoder_noise_counts > 0 for s in scenarios):
        raise ValueError("the spread kernel has no encoder noise")
    steps = round(duration * first.ctrl.rate_hz)
    laws = [s.ctrl.law for s in scenarios]
    sched = (observer_schedule(first.ctrl) if first.ctrl.velocity_estimator == "model"
             else np.zeros((1, 3)))
    ws = R.workspaces(n, True)
    loop = np.zeros((n, len(K.LOOP_FIELDS)))
    for i, s in enumerate(scenarios):
        loop[i, K.X0:K.X3 + 1] = s.plant.initial_state
    args = (R.law_index(laws), R.gains(laws, True), _sim_params(scenarios, period), sched,
            R.coefficients([s.plant.arm for s in scenarios], True),
            R.coefficients([s.ctrl.nominal for s in scenarios], True), ws, loop)
    torque_counts = np.zeros((steps, n, 2), dtype=np.int16)
    streams = [GaussStream(s.plant.current.seed) if s.plant.current.gm_sigma > 0 else None
               for s in scenarios]
    gm = np.zeros((n, 2 * BLOCK))
    codec = np.array(_torque_codec())
    run, ref = K.kernel().run_block, np.zeros(6)
    for k in range(0, steps, BLOCK):
        todo = min(BLOCK, steps - k)
        for i, g in enumerate(streams):
            if g is not None:
                gm[i, :2 * todo] = g.take(2 * todo)
        run(k, todo, period, first.plant.substeps, first.plant.model == "cylinder", codec,
            *args, gm, torque_counts, ref)
    return _metrics(scenarios, steps, period, loop, ws, torque_counts, codec)


def _percent(sum_e2: float, steps: int, yardstick: float) -> float:
    """100 RMS(e) / RMS(q_d - mean q_d); NaN for a reference that has not moved yet."""
    return float(100.0 * math.sqrt(sum_e2 / steps) / yardstick) if yardstick > 0 else math.nan


def _metrics(scenarios: Sequence[Scenario], steps: int, period: float, loop: np.ndarray,
             ws: np.ndarray, torque_counts: np.ndarray, codec: np.ndarray
             ) -> list[dict[str, Any]]:
    scale, offset = codec[0], codec[1]
    steady = steady_start(steps, period) is not None
    out = []
    for i, s in enumerate(scenarios):
        shape, rp = shape_of(s.ctrl.trajectory)
        ref = reference_table(shape, np.asarray(rp, dtype=float), steps, period)
        lp = loop[i]
        sum_e2 = lp[K.SUM_E2_0] + lp[K.SUM_E2_1]
        tau = torque_counts[:, i, :] * scale + offset
        checked = int(ws[i]["lyapunov_checked"])
        violations = int(ws[i]["lyapunov_violations"])
        final = lp[K.X0:K.X3 + 1]
        out.append({
            "percent_tracking_error": _percent(sum_e2, steps, motion_rms(ref)),
            "rms_error_rad": [math.sqrt(lp[K.SUM_E2_0] / steps),
                              math.sqrt(lp[K.SUM_E2_1] / steps)],
            "max_error_rad": [float(lp[K.MAX_E0]), float(lp[K.MAX_E1])],
            "max_error_steady_rad": ([float(lp[K.SMAX0]), float(lp[K.SMAX1])] if steady
                                     else None),
            **torque_metrics(tau, period),
            "saturation_time_s": float(int(lp[K.SAT]) * period),
            "lyapunov_checked": checked,
            "lyapunov_violations": violations,
            "lyapunov_violation_rate": violations / checked if checked else 0.0,
            "non_finite": bool(ws[i]["non_finite"]),
            "diverged": bool(not np.all(np.isfinite(final))),
        })
    return out
