"""``uwarm_hil.sim.simulate`` for N scenarios at once, vectorised over the scenario axis.

Same data path per period: encoder counts (floor, optional Gaussian noise from the plant's
own seeded stream), alpha-beta velocity, reference, law, DBC torque quantisation, frame loss
(``random.Random(drop_seed)``, feedback draw then torque draw), current (constant +
Gauss-Markov), RK4 with the plant's substeps under zero-order hold.  Each scenario's
trajectory is the scalar simulation's, element for element (see ``uwarm_hil.batch.arm``).

Only metrics leave: errors are accumulated per period; the torque trace is kept as int16
DBC counts (lossless: it is quantised), 4 bytes per scenario-period, for the spectrum and the
total variation, then reduced with ``uwarm_hil.metrics.torque_metrics``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

import numpy as np

from controller.config import ControllerConfig
from plant_emulator.plant import PlantConfig
from uwarm_common.codec import load_codec
from uwarm_hil.batch import jit
from uwarm_hil.batch.arm import Array, Coefficients, accelerations
from uwarm_hil.batch.law import BatchLaw
from uwarm_hil.batch.streams import GaussStream, UniformStream
from uwarm_hil.metrics import torque_metrics
from uwarm_hil.sim import Measurement, SimResult, simulate

BLOCK = 250  # periods of random numbers drawn at a time


@dataclass(frozen=True)
class Case:
    """One scenario: everything ``simulate`` takes (torques always DBC-quantised)."""

    ctrl: ControllerConfig
    plant: PlantConfig
    measurement: Measurement = "encoder"
    counts_per_rev: int = 1 << 20
    drop_rate: float = 0.0
    drop_seed: int = 7

    def simulate(self, duration: float) -> SimResult:
        """The ordinary scalar simulation of this scenario."""
        return simulate(self.ctrl, self.plant, duration, self.measurement, True, None,
                        self.counts_per_rev, self.drop_rate, self.drop_seed)


@dataclass
class BatchResult:
    metrics: list[dict[str, Any]]
    q: np.ndarray | None = None  # (steps, N, 2) true joint angles, only with record=True
    final_state: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))


def _torque_codec() -> tuple[float, float, float, float]:
    sig = load_codec()["TORQUE_COMMAND"].signal("TorqueCmd_Joint1")
    if not sig.signed or max(abs(sig.minimum), abs(sig.maximum)) / sig.scale >= 1 << 15:
        raise ValueError("the int16 torque trace assumes a signed 16-bit torque signal")
    return sig.scale, sig.offset, sig.minimum, sig.maximum


T = TypeVar("T")


def _uniform(values: Sequence[T]) -> T:
    if len(set(values)) != 1:
        raise ValueError(f"a batch needs one value here, got {sorted(map(str, set(values)))}")
    return values[0]


class _Streams:
    """Per-scenario random numbers for the next BLOCK periods, (N, 2 * BLOCK) or None."""

    def __init__(self, streams: list[GaussStream | UniformStream | None], n: int) -> None:
        self.streams = streams
        self.n = n
        self.any = any(s is not None for s in streams)
        self.block = np.zeros((n, 2 * BLOCK) if self.any else (n, 0))

    def refill(self, periods: int) -> None:
        if not self.any:
            return
        for i, s in enumerate(self.streams):
            if s is not None:
                self.block[i, : 2 * periods] = s.take(2 * periods)

    def pair(self, j: int) -> tuple[Array, Array]:
        return self.block[:, 2 * j], self.block[:, 2 * j + 1]


Engine = Literal["auto", "numba", "numpy"]


def resolve_engine(engine: str) -> Engine:
    """"auto" is numba where it is installed, numpy otherwise."""
    if engine == "auto":
        return "numba" if jit.AVAILABLE else "numpy"
    if engine == "numba" and not jit.AVAILABLE:
        raise ValueError("engine 'numba' needs numba: pip install -e '.[fast]'")
    if engine == "numba":
        return "numba"
    if engine == "numpy":
        return "numpy"
    raise ValueError(f"engine {engine!r}: expected auto, numba or numpy")


def simulate_batch(cases: Sequence[Case], duration: float, record: bool = False,
                   engine: Engine = "auto") -> BatchResult:
    """All ``cases`` over ``duration``; ``record`` keeps the true q trace (tests).

    ``engine``: the compiled per-scenario loop (numba) or the vectorised numpy one; both
    are the scalar simulation to the bit."""
    use = resolve_engine(engine)
    with np.errstate(divide="ignore", invalid="ignore"):  # b = 0 branches, overridden
        return _simulate_batch(cases, duration, record, use == "numba")


def _simulate_batch(cases: Sequence[Case], duration: float, record: bool,
                    compiled: bool) -> BatchResult:
    n = len(cases)
    ctrls = [c.ctrl for c in cases]
    plants = [c.plant for c in cases]
    rate = _uniform([c.rate_hz for c in ctrls])
    if any(abs(p.rate_hz - rate) > 1e-9 for p in plants):
        raise ValueError("controller and plant rates must match in simulation")
    period = ctrls[0].period
    substeps = int(_uniform([p.substeps for p in plants]))
    model = _uniform([p.model for p in plants])
    measurement = _uniform([c.measurement for c in cases])
    steps = round(duration * rate)
    scale, offset, tmin, tmax = _torque_codec()

    plant_k = Coefficients.of([p.arm for p in plants])
    law = BatchLaw([c.law for c in ctrls], [c.nominal for c in ctrls], period)
    tau_max = np.array([c.law.tau_max for c in ctrls])
    limit = np.array([p.torque_limit for p in plants])
    limited = limit > 0.0
    x0, x1, x2, x3 = (np.array([p.initial_state[i] for p in plants], dtype=float)
                      for i in range(4))
    # reference
    a1 = np.array([c.trajectory.amplitude1 for c in ctrls])
    a2 = np.array([c.trajectory.amplitude2 for c in ctrls])
    w = np.array([2.0 * math.pi / c.trajectory.period for c in ctrls])
    a1w, a2w = a1 * w, a2 * w
    a1ww, a2ww = a1w * w, -a2 * w * w
    # encoder and velocity estimator
    cpr = np.array([float(c.counts_per_rev) for c in cases])
    rad_per_count = np.array([2.0 * math.pi / c.counts_per_rev for c in cases])
    counts_per_rad = cpr / (2.0 * math.pi)
    rr = [math.exp(-2.0 * math.pi * c.velocity_bandwidth_hz * period) for c in ctrls]
    ab_alpha = np.array([1.0 - r * r for r in rr])
    ab_beta = np.array([(1.0 - r) ** 2 for r in rr])
    pos1, pos2, vel1, vel2 = (np.zeros(n) for _ in range(4))
    vel_started = np.zeros(n, bool)
    noise_sigma = np.array([p.encoder_noise_counts for p in plants])
    noisy = noise_sigma > 0.0
    noise = _Streams([GaussStream(p.seed) if p.encoder_noise_counts > 0 else None
                      for p in plants], n)
    # current: constant part plus Gauss-Markov per axis, stepped once per period
    cur = [p.current for p in plants]
    cur_on = np.array([c.active for c in cur])
    angle = [math.radians(c.direction_deg) for c in cur]
    base_x = np.array([c.speed * math.cos(a) for c, a in zip(cur, angle, strict=True)])
    base_y = np.array([c.speed * math.sin(a) for c, a in zip(cur, angle, strict=True)])
    gm_k = np.array([period / c.gm_tau for c in cur])
    gm_g = np.array([c.gm_sigma * math.sqrt(2.0 * (period / c.gm_tau)) for c in cur])
    gm_on = np.array([c.gm_sigma > 0 for c in cur])
    gm_x, gm_y = np.zeros(n), np.zeros(n)
    cx, cy = np.zeros(n), np.zeros(n)
    gm = _Streams([GaussStream(c.seed) if c.gm_sigma > 0 else None for c in cur], n)
    # frame loss
    drop_p = np.array([c.drop_rate for c in cases])
    loss = _Streams([UniformStream(c.drop_seed) if c.drop_rate > 0 else None for c in cases], n)
    since = np.ones(n)
    cmd1, cmd2, app1, app2 = (np.zeros(n) for _ in range(4))
    # metrics accumulated per period
    sum_e2 = np.zeros((n, 2))
    max_e = np.zeros((n, 2))
    sat_periods = np.zeros(n, dtype=np.int64)
    torque_counts = np.zeros((steps, n, 2), dtype=np.int16)
    q_trace = np.zeros((steps, n, 2)) if record else None

    if compiled:
        sim = np.stack([cpr / (2.0 * math.pi), rad_per_count, ab_alpha, ab_beta, noise_sigma,
                        base_x, base_y, gm_k, gm_g, gm_on, cur_on, drop_p, limit, a1, a2, w,
                        a1w, a2w, a1ww, a2ww], axis=1)
        final, lyap = _run_compiled(law, plant_k, sim, x0, x1, x2, x3, steps, period,
                                    substeps, model == "cylinder", measurement == "encoder",
                                    (scale, offset, tmin, tmax), noise, gm, loss, sum_e2, max_e,
                                    sat_periods, torque_counts, q_trace)
        metrics = _metrics(cases, steps, period, sum_e2, max_e, sat_periods, torque_counts,
                           scale, offset, lyap, final, tau_max)
        return BatchResult(metrics, q_trace, final)
    h = period / substeps
    half = 0.5 * h
    sixth = h / 6.0
    for k in range(steps):
        j = k % BLOCK
        if j == 0:
            todo = min(BLOCK, steps - k)
            noise.refill(todo)
            gm.refill(todo)
            loss.refill(todo)
        t = k * period
        # measurement
        if measurement == "encoder":
            c1 = x0 * counts_per_rad
            c2 = x1 * counts_per_rad
            if noise.any:
                z1, z2 = noise.pair(j)
                c1 = np.where(noisy, c1 + (0.0 + z1 * noise_sigma), c1)
                c2 = np.where(noisy, c2 + (0.0 + z2 * noise_sigma), c2)
            qm1 = np.floor(c1) * rad_per_count
            qm2 = np.floor(c2) * rad_per_count
        else:
            qm1, qm2 = x0, x1
        if loss.any:
            u_fb, u_tq = loss.pair(j)
            received = ~(u_fb < drop_p)
            torque_lost = u_tq < drop_p
        else:
            received = None
            torque_lost = None
        if measurement == "encoder":
            dt_v = period * since
            pred1 = pos1 + vel1 * dt_v
            pred2 = pos2 + vel2 * dt_v
            res1 = qm1 - pred1
            res2 = qm2 - pred2
            upd = vel_started if received is None else vel_started & received
            init = ~vel_started if received is None else ~vel_started & received
            pos1 = np.where(upd, pred1 + ab_alpha * res1, np.where(init, qm1, pos1))
            pos2 = np.where(upd, pred2 + ab_alpha * res2, np.where(init, qm2, pos2))
            vel1 = np.where(upd, vel1 + ab_beta * res1 / dt_v, np.where(init, 0.0, vel1))
            vel2 = np.where(upd, vel2 + ab_beta * res2 / dt_v, np.where(init, 0.0, vel2))
            vel_started = vel_started | init
            qv1, qv2 = vel1, vel2
        else:
            qv1, qv2 = x2, x3
        # reference at t
        cw = np.cos(w * t)
        sw = np.sin(w * t)
        ref = (a1 * (1.0 - cw), a2 * sw, a1w * sw, a2w * cw, a1ww * cw, a2ww * sw)
        tau1, tau2 = law.step(qm1, qm2, qv1, qv2, ref, received)
        # DBC torque quantisation (round half even, as Python's round)
        r1 = np.rint((np.clip(np.nan_to_num(tau1, nan=0.0), tmin, tmax) - offset) / scale)
        r2 = np.rint((np.clip(np.nan_to_num(tau2, nan=0.0), tmin, tmax) - offset) / scale)
        if received is None:
            cmd1, cmd2 = r1, r2
            since = np.ones(n)
        else:
            cmd1 = np.where(received, r1, cmd1)
            cmd2 = np.where(received, r2, cmd2)
            since = np.where(received, 1.0, since + 1.0)
        if torque_lost is None:
            app1, app2 = cmd1, cmd2
        else:
            app1 = np.where(torque_lost, app1, cmd1)
            app2 = np.where(torque_lost, app2, cmd2)
        torque_counts[k, :, 0] = app1
        torque_counts[k, :, 1] = app2
        u1 = app1 * scale + offset
        u2 = app2 * scale + offset
        # metrics at t_k (state before the step, as the scalar trace records it)
        e1 = ref[0] - x0
        e2 = ref[1] - x1
        sum_e2[:, 0] += e1 * e1
        sum_e2[:, 1] += e2 * e2
        np.maximum(max_e[:, 0], np.abs(e1), out=max_e[:, 0])
        np.maximum(max_e[:, 1], np.abs(e2), out=max_e[:, 1])
        sat_periods += (np.abs(u1) >= tau_max[:, 0]) | (np.abs(u2) >= tau_max[:, 1])
        if q_trace is not None:
            q_trace[k, :, 0] = x0
            q_trace[k, :, 1] = x1
        # plant
        if limited.any():
            u1 = np.where(limited, np.clip(u1, -limit, limit), u1)
            u2 = np.where(limited, np.clip(u2, -limit, limit), u2)
        current = None
        if cur_on.any():
            if gm.any:
                g1, g2 = gm.pair(j)
                gm_x = np.where(gm_on, gm_x + (-gm_x * gm_k + gm_g * g1), gm_x)
                gm_y = np.where(gm_on, gm_y + (-gm_y * gm_k + gm_g * g2), gm_y)
            cx = np.where(cur_on, base_x + gm_x, cx)
            cy = np.where(cur_on, base_y + gm_y, cy)
            current = (cx, cy, (cx != 0.0) | (cy != 0.0))
        for _ in range(substeps):
            k1a, k1b = accelerations(x0, x1, x2, x3, u1, u2, plant_k, model, current)
            t0, t1, t2, t3 = x0 + half * x2, x1 + half * x3, x2 + half * k1a, x3 + half * k1b
            k2a, k2b = accelerations(t0, t1, t2, t3, u1, u2, plant_k, model, current)
            s0, s1, s2, s3 = x0 + half * t2, x1 + half * t3, x2 + half * k2a, x3 + half * k2b
            k3a, k3b = accelerations(s0, s1, s2, s3, u1, u2, plant_k, model, current)
            v0, v1, v2, v3 = x0 + h * s2, x1 + h * s3, x2 + h * k3a, x3 + h * k3b
            k4a, k4b = accelerations(v0, v1, v2, v3, u1, u2, plant_k, model, current)
            x0, x1, x2, x3 = (x0 + sixth * (x2 + 2.0 * t2 + 2.0 * s2 + v2),
                              x1 + sixth * (x3 + 2.0 * t3 + 2.0 * s3 + v3),
                              x2 + sixth * (k1a + 2.0 * k2a + 2.0 * k3a + k4a),
                              x3 + sixth * (k1b + 2.0 * k2b + 2.0 * k3b + k4b))
    final = np.stack([x0, x1, x2, x3], axis=1)
    lyap = np.stack([law.lyapunov_checked, law.lyapunov_violations], axis=1)
    metrics = _metrics(cases, steps, period, sum_e2, max_e, sat_periods, torque_counts,
                       scale, offset, lyap, final, tau_max)
    return BatchResult(metrics, q_trace, final)


def _run_compiled(law: BatchLaw, plant_k: Coefficients, sim: Array, x0: Array, x1: Array,
                  x2: Array, x3: Array, steps: int, period: float, substeps: int,
                  cylinder: bool, encoder: bool, codec: tuple[float, float, float, float],
                  noise: _Streams, gm: _Streams, loss: _Streams, sum_e2: Array, max_e: Array,
                  sat_periods: Array, torque_counts: Array, q_trace: Array | None
                  ) -> tuple[Array, Array]:
    """The period loop in ``jit.run_block``, a block of random numbers at a time; fills
    the metric accumulators in place and returns (final state, Lyapunov counts)."""
    n = law.n
    lp = np.stack([law.switch, law.pid.astype(float), law.fixed.astype(float), *law.lam,
                   *law.lam2, *law.smc_gain, *law.n1, *law.n2, *law.tau_max, law.alpha,
                   law.bound, law.beta, law.eta, law.band, law.inv_s, law.inv_sd, law.inv_phi,
                   law.kfixed], axis=1)
    par = np.ascontiguousarray(np.concatenate([lp, sim], axis=1))
    assert par.shape[1] == len(jit.PARAM_FIELDS)

    def coef(k: Coefficients) -> Array:
        return np.ascontiguousarray(np.stack([getattr(k, f) for f in jit.COEF_FIELDS], axis=1))

    state = np.zeros((n, len(jit.STATE_FIELDS)))
    state[:, jit.X0], state[:, jit.X1], state[:, jit.X2], state[:, jit.X3] = x0, x1, x2, x3
    state[:, jit.SINCE] = 1.0
    counts = np.zeros((n, len(jit.COUNT_FIELDS)), dtype=np.int64)
    trace = q_trace if q_trace is not None else np.zeros((1, 1, 2))
    pk, nk = coef(plant_k), coef(law.coef)
    for k in range(0, steps, BLOCK):
        todo = min(BLOCK, steps - k)
        noise.refill(todo)
        gm.refill(todo)
        loss.refill(todo)
        jit.run_block(k, todo, period, substeps, cylinder, encoder, np.array(codec), par, pk,
                      nk, state, counts, noise.block, gm.block, loss.block, torque_counts,
                      trace, q_trace is not None)
    sum_e2[:, 0], sum_e2[:, 1] = state[:, jit.SUM_E2_0], state[:, jit.SUM_E2_1]
    max_e[:, 0], max_e[:, 1] = state[:, jit.MAX_E0], state[:, jit.MAX_E1]
    sat_periods[:] = counts[:, jit.SAT]
    final = state[:, [jit.X0, jit.X1, jit.X2, jit.X3]].copy()
    return final, counts[:, [jit.LYAP_CHECKED, jit.LYAP_VIOL]]


def _metrics(cases: Sequence[Case], steps: int, period: float, sum_e2: Array, max_e: Array,
             sat_periods: Array, torque_counts: Array, scale: float, offset: float,
             lyap: Array, final: Array, tau_max: Array) -> list[dict[str, Any]]:
    t = np.arange(steps) * period
    out = []
    for i, c in enumerate(cases):
        tr = c.ctrl.trajectory
        wt = (2.0 * math.pi / tr.period) * t
        ref = np.stack([tr.amplitude1 * (1.0 - np.cos(wt)), tr.amplitude2 * np.sin(wt)], axis=1)
        motion = ref - ref.mean(axis=0)
        tau = torque_counts[:, i, :] * scale + offset
        checked = int(lyap[i, 0])
        m: dict[str, Any] = {
            "percent_tracking_error": float(
                100.0 * np.sqrt((sum_e2[i, 0] + sum_e2[i, 1]) / steps)
                / np.sqrt(np.mean(np.sum(motion**2, axis=1)))),
            "rms_error_rad": [float(v) for v in np.sqrt(sum_e2[i] / steps)],
            "max_error_rad": [float(v) for v in max_e[i]],
            **torque_metrics(tau, period),
            "saturation_time_s": float(sat_periods[i] * period),
            "lyapunov_checked": checked,
            "lyapunov_violations": int(lyap[i, 1]),
            "lyapunov_violation_rate": int(lyap[i, 1]) / checked
            if checked else 0.0,
            "diverged": bool(not np.all(np.isfinite(final[i]))),
        }
        out.append(m)
    return out
