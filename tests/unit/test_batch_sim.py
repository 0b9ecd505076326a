"""The batch simulator against the scalar simulation, part by part and end to end.

The end-to-end check runs 20 random scenarios (all five laws, encoder resolutions, encoder
noise, currents, frame loss, both plant models) through ``simulate_batch``, with each engine
(numba where installed, the same kernel as plain Python), and, one by one, through the
ordinary ``simulate``.  CI runs
them over 2 s to stay quick; set UWARM_BATCH_AGREEMENT_S=10 for the full 10 s check.
"""

from __future__ import annotations

import math
import os
import random
from dataclasses import replace

import numpy as np
import pytest

from controller.laws.steps import kfuzz_exact
from controller.trajectory import Trajectory
from plant_emulator.physics.arm import PlantConfig
from plant_emulator.physics.current import CurrentConfig
from uwarm_common.arm_model import ArmParams, accelerations, arm_accelerations
from uwarm_hil.experiments import experiment
from uwarm_hil.simulation.batch import jit
from uwarm_hil.simulation.batch import records as R
from uwarm_hil.simulation.batch.compile import Kernel
from uwarm_hil.simulation.batch.sim import Case, simulate_batch
from uwarm_hil.simulation.batch.streams import GaussStream, UniformStream, box_muller
from uwarm_hil.simulation.closed_loop import SimResult
from uwarm_hil.simulation.metrics import tracking_metrics

AGREEMENT_S = float(os.environ.get("UWARM_BATCH_AGREEMENT_S", "2"))
ALL_LAWS = ("smc", "sm_pidfc_sign", "sm_pidfc_exp", "smc_boundary", "sm_pidfc_fixed")
ENGINES = [pytest.param("numba", marks=pytest.mark.skipif(not jit.AVAILABLE,
                                                          reason="numba is not installed")),
           "python"]


def test_streams_are_the_scalar_random_streams() -> None:
    for seed in (0, 1, 12345, 2**40 + 3):
        r = random.Random(seed)
        expected = [r.gauss(0.0, 1.0) for _ in range(3000)]
        g = GaussStream(seed)
        got = np.concatenate([g.take(1000), g.take(500), g.take(1500)])
        assert np.array_equal(got, expected)
        uniforms = UniformStream(seed).take(3000)  # both Box-Muller paths, whichever is used
        assert np.array_equal(box_muller(uniforms), expected)
        if jit.AVAILABLE:
            assert np.array_equal(jit.box_muller(uniforms), expected)
        r = random.Random(seed)
        u = UniformStream(seed)
        assert np.array_equal(u.take(777), [r.random() for _ in range(777)])


def _compiled(fn):  # type: ignore[no-untyped-def]
    return Kernel({"fn": fn}).fn


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed")
def test_the_compiled_centroid_is_the_scalar_one_to_the_bit() -> None:
    rng = np.random.default_rng(3)
    s = np.concatenate([rng.uniform(-1.5, 1.5, 4000), np.linspace(-1, 1, 41)])
    d = np.concatenate([rng.uniform(-1.5, 1.5, 4000), np.linspace(-1, 1, 41)[::-1]])
    fast = _compiled(kfuzz_exact)
    assert [fast(a, b) for a, b in zip(s, d, strict=True)] == [
        kfuzz_exact(float(a), float(b)) for a, b in zip(s, d, strict=True)]


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("model", ["paper", "cylinder"])
@pytest.mark.parametrize("flowing", [False, True])
def test_the_compiled_arm_terms_are_the_scalar_ones_to_the_bit(model: str,
                                                                flowing: bool) -> None:
    rng = np.random.default_rng(5)
    n = 500
    arms = [ArmParams().scaled(m1=f, cd2=g, kc1=h)
            for f, g, h in rng.uniform(0.7, 1.3, (n, 3))]
    q1, q2, qd1, qd2, t1, t2 = (rng.normal(0, s, n) for s in (1, 1, 2, 2, 20, 5))
    qd1[::9] = 0.0  # Coulomb sign(0)
    b = rng.normal(0, 3, n)
    b[::7] = 0.0  # a still link 2 (strip drag's b = 0 branch)
    qd2 = np.where(b == 0.0, -qd1, qd2)
    cx = rng.normal(0, 0.3, n) if flowing else np.zeros(n)
    cy = rng.normal(0, 0.3, n) if flowing else np.zeros(n)
    if flowing:
        cx[::5] = cy[::5] = 0.0  # mixed still and flowing water
    fast = _compiled(arm_accelerations)
    k = R.coefficients(arms, compiled=True)
    cyl = model == "cylinder"
    got = [fast(*v, k[i], cyl, x, y) for i, (*v, x, y) in
           enumerate(zip(q1, q2, qd1, qd2, t1, t2, cx, cy, strict=True))]
    expected = [accelerations(*(float(a) for a in v), p, model, float(x), float(y))  # type: ignore[arg-type]
                for *v, p, x, y in zip(q1, q2, qd1, qd2, t1, t2, arms, cx, cy, strict=True)]
    assert got == expected


def random_cases(count: int, seed: int) -> list[Case]:
    rng = random.Random(seed)
    cases = []
    for i in range(count):
        law_name = ALL_LAWS[i % len(ALL_LAWS)]
        cfg = experiment.controller_config("paper", law_name, rng.uniform(0.5, 2.0))
        cfg = replace(cfg, trajectory=Trajectory(rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8),
                                                 rng.uniform(4.0, 12.0)))
        arm_p = ArmParams().scaled(m1=rng.uniform(0.7, 1.3), cd2=rng.uniform(0.7, 1.3),
                                   kc1=rng.uniform(0.7, 1.3))
        current = CurrentConfig(speed=rng.choice([0.0, 0.3]), direction_deg=rng.uniform(0, 360),
                                gm_sigma=rng.choice([0.0, 0.05]), seed=i)
        plant = PlantConfig(model="paper", arm=arm_p, encoder_noise_counts=rng.choice([0, 2.0]),
                            current=current, seed=100 + i)
        cases.append(Case(cfg, plant, "encoder", rng.choice([1 << 12, 1 << 16, 1 << 20]),
                          rng.choice([0.0, 0.02]), 1000 + i))
    return cases


@pytest.fixture(scope="module")
def scalar_runs() -> tuple[list[Case], list[SimResult]]:
    """20 random scenarios and their ordinary scalar simulations (shared by both engines)."""
    cases = random_cases(20, seed=5)
    # every feature is exercised somewhere in the set
    assert {c.ctrl.law.law for c in cases} == set(ALL_LAWS)
    assert any(c.drop_rate > 0 for c in cases) and any(c.plant.current.active for c in cases)
    assert any(c.plant.encoder_noise_counts > 0 for c in cases)
    return cases, [c.simulate(AGREEMENT_S) for c in cases]


@pytest.mark.parametrize("engine", ENGINES)
def test_twenty_random_scenarios_agree_with_the_scalar_simulation(
        engine: str, scalar_runs: tuple[list[Case], list[SimResult]]) -> None:
    cases, runs = scalar_runs
    batch = simulate_batch(cases, AGREEMENT_S, record=True, engine=engine)  # type: ignore[arg-type]
    assert batch.q is not None
    for i, (c, r) in enumerate(zip(cases, runs, strict=True)):
        dq = np.max(np.abs(r.trace[:, 1:3] - batch.q[:, i, :]))
        assert dq <= 1e-9, f"scenario {i} ({c.ctrl.law.law}): max |dq| = {dq:.3g} rad"
        m = tracking_metrics(r.col("t"), r.trace[:, 1:3], r.trace[:, 5:7], r.trace[:, 7:9],
                             r.period)
        b = batch.metrics[i]
        for key in ("chattering_tv_nm_per_s", "torque_hf_power_fraction"):
            assert b[key] == m[key], key  # same torque samples, same code
        assert math.isclose(b["percent_tracking_error"], m["percent_tracking_error"],
                            rel_tol=1e-9)  # accumulated vs pairwise sums
        assert b["max_error_rad"] == m["max_error_rad"]
        assert b["lyapunov_violations"] == r.lyapunov_violations
        assert b["lyapunov_checked"] == r.lyapunov_checked


@pytest.mark.parametrize("engine", ENGINES)
def test_cylinder_plant_and_ideal_measurement_agree(engine: str) -> None:
    cases = [replace(c, plant=replace(c.plant, model="cylinder"), measurement="ideal")
             for c in random_cases(10, seed=9)]
    batch = simulate_batch(cases, 0.5, record=True, engine=engine)  # type: ignore[arg-type]
    assert batch.q is not None
    for i, c in enumerate(cases):
        assert np.array_equal(c.simulate(0.5).trace[:, 1:3], batch.q[:, i, :])
