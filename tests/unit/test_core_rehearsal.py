"""The real-time node's cache warming (``controller.rehearsal.Rehearsal``) and the per-cycle
micro-optimisations must not change a single torque: a core rehearsed before every step
gives bit-for-bit the torques of one that is not, and the closed-form fuzzy tuner equals the
rule loop it was unrolled from (issue 21)."""

from __future__ import annotations

import math
import random
from dataclasses import replace
from pathlib import Path

from controller.config import ControllerConfig, load_controller_config
from controller.contract import Sample
from controller.core import ControllerCore
from controller.laws.steps import _OUT_INDEX, _half, kfuzz_exact
from controller.rehearsal import Rehearsal
from uwarm_common.arm_model import ArmParams, mass_matrix, terms

CPR = 1 << 20
ROOT = Path(__file__).resolve().parents[2]


def _torques(cfg: ControllerConfig, rehearse: bool) -> list[tuple[float, float]]:
    core = ControllerCore.of(cfg, CPR)
    core.start()
    rehearsal = Rehearsal(core)
    out = []
    for k in range(600):  # the reference moves the arm: a sampled sine, 1 period apart
        q1 = 0.5 * (1.0 - math.cos(0.6 * k * 1e-3)) + 1e-4 * math.sin(k)
        q2 = 0.5 * math.sin(0.6 * k * 1e-3)
        periods = 3 if k == 300 else 1  # one gap of two lost frames
        sample = Sample(k, q1 * CPR / (2 * math.pi), q2 * CPR / (2 * math.pi), periods,
                        periods, 0, 0.0, not cfg.lockstep, k == 0, False, False, False)
        if rehearse:
            rehearsal.run()
        tau = core.step(sample, True, 3e-4 if not cfg.lockstep else 0.0)
        out.append((tau[0], tau[1]))
    return out


def test_rehearsing_before_every_step_changes_no_torque() -> None:
    op = load_controller_config(ROOT / "configs" / "operating-point.toml")
    for cfg in (op, replace(op, lockstep=True), ControllerConfig(),
                replace(op, velocity_estimator="alpha_beta")):
        plain, rehearsed = _torques(cfg, False), _torques(cfg, True)
        assert plain == rehearsed  # exact: repr-equal floats, not approx
        assert any(t != (0.0, 0.0) for t in plain)


def _kfuzz_loop(s_n: float, sdot_n: float) -> float:
    """The rule loop as it was before the unrolling (the reference)."""
    x = (min(max(s_n, -1.0), 1.0) + 1.0) * 2.0
    y = min(max(sdot_n, -1.0), 1.0) + 1.0
    i, j = min(int(x), 3), min(int(y), 1)
    mu_s, mu_d = (1.0 - (x - i), x - i), (1.0 - (y - j), y - j)
    w = [0.0, 0.0, 0.0]
    for dj in (0, 1):
        for di in (0, 1):
            strength = mu_s[di] if mu_s[di] < mu_d[dj] else mu_d[dj]
            k = _OUT_INDEX[(j + dj) * 5 + i + di]
            if strength > w[k]:
                w[k] = strength
    area1, moment1 = _half(w[0], w[1])
    area2, moment2 = _half(w[1], w[2])
    area = 0.5 * (area1 + area2)
    return 0.5 if area <= 0.0 else 0.25 * (moment1 + moment2 + area2) / area


def test_the_unrolled_fuzzy_rules_equal_the_loop_bit_for_bit() -> None:
    rng = random.Random(21)
    edges = [0.0, -0.0, 1.0, -1.0, 0.5, -0.5, 0.25, 1e-300, 2.0, -2.0, math.inf, -math.inf]
    for _ in range(20000):
        s = rng.choice(edges) if rng.random() < 0.2 else rng.uniform(-1.5, 1.5)
        sd = rng.choice(edges) if rng.random() < 0.2 else rng.uniform(-1.5, 1.5)
        assert kfuzz_exact(s, sd) == _kfuzz_loop(s, sd), (s, sd)
    try:
        kfuzz_exact(math.nan, 0.0)
    except ValueError:
        pass  # as before: a NaN is refused, never a silent gain
    else:
        raise AssertionError("kfuzz_exact took a NaN")


def test_the_mass_matrix_alone_is_the_terms_mass_matrix() -> None:
    rng = random.Random(22)
    for params in (ArmParams(), ArmParams().scaled(m1=1.3, m2=0.7)):
        for model in ("paper", "cylinder"):
            for _ in range(2000):
                q2 = rng.uniform(-7.0, 7.0)
                t = terms(rng.uniform(-3, 3), q2, rng.uniform(-3, 3), rng.uniform(-3, 3),
                          params, model)
                m = mass_matrix(math.cos(q2), params.coefficients, model == "cylinder")
                assert m == (t.m11, t.m12, t.m22)
