"""``uwarm_hil.simulation.closed_loop.simulate`` for N scenarios at once, in one compiled loop.

Same data path per period: encoder counts (floor, optional Gaussian noise from the plant's own
seeded stream), alpha-beta velocity, reference, law, DBC torque quantisation, frame loss
(``random.Random(drop_seed)``, feedback draw then torque draw), current (constant +
Gauss-Markov), RK4 with the plant's substeps under zero-order hold
(``uwarm_hil.simulation.batch.jit``, on the laws' and the arm model's own functions).  Each
scenario's trajectory is the scalar simulation's, to the bit.

Only metrics leave: errors are accumulated per period; the torque trace is kept as int16
DBC counts (lossless: it is quantised), 4 bytes per scenario-period, for the spectrum and the
total variation, then reduced with ``uwarm_hil.simulation.metrics.torque_metrics``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

import numpy as np

from controller.config import ControllerConfig
from plant_emulator.physics.arm import PlantConfig
from uwarm_common.codec import load_codec
from uwarm_hil.simulation.batch import jit
from uwarm_hil.simulation.batch import records as R
from uwarm_hil.simulation.batch.streams import GaussStream, UniformStream
from uwarm_hil.simulation.closed_loop import Measurement, SimResult, simulate
from uwarm_hil.simulation.metrics import torque_metrics

BLOCK = 250  # periods of random numbers drawn at a time
Array = np.ndarray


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
    """Per-scenario random numbers for the next BLOCK periods, (N, 2 * BLOCK): zeros for a
    scenario without the stream (the kernel reads them unconditionally, then ignores them)."""

    def __init__(self, streams: list[GaussStream | UniformStream | None], n: int) -> None:
        self.streams = streams
        self.block = np.zeros((n, 2 * BLOCK))

    def refill(self, periods: int) -> None:
        for i, s in enumerate(self.streams):
            if s is not None:
                self.block[i, : 2 * periods] = s.take(2 * periods)


Engine = Literal["auto", "numba", "python", "numpy"]


def resolve_engine(engine: str) -> Literal["numba", "python"]:
    """"auto" is numba where it is installed, else the same kernel as plain Python
    ("numpy", the vectorised copy of the laws that this replaced, is read as "python")."""
    if engine == "auto":
        return "numba" if jit.AVAILABLE else "python"
    if engine == "numba" and not jit.AVAILABLE:
        raise ValueError("engine 'numba' needs numba: pip install -e '.[fast]'")
    if engine == "numba":
        return "numba"
    if engine in ("python", "numpy"):
        return "python"
    raise ValueError(f"engine {engine!r}: expected auto, numba or python")


def simulate_batch(cases: Sequence[Case], duration: float, record: bool = False,
                   engine: Engine = "auto") -> BatchResult:
    """All ``cases`` over ``duration``; ``record`` keeps the true q trace (tests).

    ``engine``: the kernel compiled (numba) or run as plain Python (slow: the node's own
    code path, scenario by scenario); the same functions, so the same bits."""
    compiled = resolve_engine(engine) == "numba"
    with np.errstate(divide="ignore", invalid="ignore"):
        return _simulate_batch(cases, duration, record, compiled)


def _loop_params(cases: Sequence[Case]) -> np.ndarray:
    """``jit.PARAM_FIELDS`` per scenario."""
    rows = []
    for c in cases:
        ctrl, plant, cur = c.ctrl, c.plant, c.plant.current
        tr, period = ctrl.trajectory, ctrl.period
        coefficients = tr.coefficients()  # laws.steps.reference's: the paper's reference
        if coefficients is None:
            raise ValueError(f"the batch runs the paper's reference only, not {tr!r}")
        a1, a2, w, a1w, a2w, a1ww, a2ww = coefficients
        r = math.exp(-2.0 * math.pi * ctrl.velocity_bandwidth_hz * period)
        angle = math.radians(cur.direction_deg)
        row = {"counts_per_rad": float(c.counts_per_rev) / (2.0 * math.pi),
               "rad_per_count": 2.0 * math.pi / c.counts_per_rev, "ab_alpha": 1.0 - r * r,
               "ab_beta": (1.0 - r) ** 2, "noise_sigma": plant.encoder_noise_counts,
               "base_x": cur.speed * math.cos(angle), "base_y": cur.speed * math.sin(angle),
               "gm_k": period / cur.gm_tau,
               "gm_g": cur.gm_sigma * math.sqrt(2.0 * (period / cur.gm_tau)),
               "gm_on": float(cur.gm_sigma > 0), "cur_on": float(cur.active),
               "drop_p": c.drop_rate, "limit": plant.torque_limit, "a1": a1,
               "a2": a2, "w": w, "a1w": a1w, "a2w": a2w, "a1ww": a1ww, "a2ww": a2ww}
        rows.append([float(row[f]) for f in jit.PARAM_FIELDS])
    return np.array(rows, dtype=float).reshape(len(cases), len(jit.PARAM_FIELDS))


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
    cylinder = _uniform([p.model for p in plants]) == "cylinder"
    encoder = _uniform([c.measurement for c in cases]) == "encoder"
    steps = round(duration * rate)
    codec = np.array(_torque_codec())
    state = np.zeros((n, len(jit.STATE_FIELDS)))
    state[:, jit.X0:jit.X3 + 1] = [p.initial_state for p in plants]
    state[:, jit.SINCE] = 1.0
    rows: Any = state if compiled else state.tolist()
    ws = R.workspaces(n, compiled)
    args = (R.law_index([c.law for c in ctrls]), _loop_params(cases),
            R.gains([c.law for c in ctrls], compiled),
            R.coefficients([p.arm for p in plants], compiled),
            R.coefficients([c.nominal for c in ctrls], compiled), ws, rows)
    noise = _Streams([GaussStream(p.seed) if p.encoder_noise_counts > 0 else None
                      for p in plants], n)
    gm = _Streams([GaussStream(p.current.seed) if p.current.gm_sigma > 0 else None
                   for p in plants], n)
    loss = _Streams([UniformStream(c.drop_seed) if c.drop_rate > 0 else None for c in cases], n)
    torque_counts = np.zeros((steps, n, 2), dtype=np.int16)
    q_trace = np.zeros((steps, n, 2)) if record else None
    run = jit.kernel().run_block if compiled else jit.run_block
    ref: Any = np.zeros(6) if compiled else [0.0] * 6
    for k in range(0, steps, BLOCK):
        todo = min(BLOCK, steps - k)
        for s in (noise, gm, loss):
            s.refill(todo)
        run(k, todo, period, substeps, cylinder, encoder, codec, *args, noise.block, gm.block,
            loss.block, torque_counts, q_trace if record else np.zeros((1, 1, 2)), record, ref)
    state = np.asarray(rows, dtype=float)
    final = state[:, jit.X0:jit.X3 + 1].copy()
    lyap = np.stack([R.ws_column(ws, "lyapunov_checked"),
                     R.ws_column(ws, "lyapunov_violations")], axis=1)
    tau_max = np.array([c.law.tau_max for c in ctrls])
    metrics = _metrics(cases, steps, period, state[:, [jit.SUM_E2_0, jit.SUM_E2_1]],
                       state[:, [jit.MAX_E0, jit.MAX_E1]], state[:, jit.SAT].astype(np.int64),
                       torque_counts, codec[0], codec[1], lyap, final, tau_max)
    return BatchResult(metrics, q_trace, final)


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
