"""The fuzzy tuner: closed-form evaluator vs scikit-fuzzy (the reference) and vs numpy."""

from __future__ import annotations

import numpy as np
import pytest

from controller.fuzzy import RULES, FuzzyScaling, build_skfuzzy_system, mamdani_centroid
from controller.laws.steps import FuzzyTuner, kfuzz_exact


@pytest.fixture(scope="module")
def skfuzzy_sim():
    return build_skfuzzy_system(resolution=2001)


def test_matches_scikit_fuzzy_on_a_grid(skfuzzy_sim) -> None:
    """<= 1e-3 of the output range on a 21 x 21 grid (plus off-grid points)."""
    axis = np.linspace(-1.0, 1.0, 21)
    rng = np.random.default_rng(3)
    points = [(a, b) for a in axis for b in axis] + [tuple(p) for p in
                                                     rng.uniform(-1, 1, (60, 2))]
    worst = 0.0
    for s, sd in points:
        skfuzzy_sim.input["s"] = s
        skfuzzy_sim.input["sdot"] = sd
        skfuzzy_sim.compute()
        worst = max(worst, abs(kfuzz_exact(s, sd) - skfuzzy_sim.output["kfuzz"]))
    assert worst <= 1e-3, worst
    print(f"max |closed form - scikit-fuzzy| over {len(points)} points: {worst:.2e}")


def test_closed_form_equals_vectorised_exact_centroid() -> None:
    rng = np.random.default_rng(5)
    pts = rng.uniform(-1.3, 1.3, (20000, 2))
    vec = mamdani_centroid(pts[:, 0], pts[:, 1])
    scalar = np.array([kfuzz_exact(a, b) for a, b in pts])
    assert np.max(np.abs(vec - scalar)) < 1e-12


def test_rule_table_extremes() -> None:
    # ZE and Z fire alone: only S (0, 0, 0.5) at full strength, centroid 1/6
    assert kfuzz_exact(0.0, 0.0) == pytest.approx(1 / 6)
    # PB fires alone (B for every s'): centroid of B (0.5, 1, 1) is 5/6
    for sd in (-1.0, 0.0, 1.0):
        assert kfuzz_exact(1.0, sd) == pytest.approx(5 / 6)
    # ZE with N -> M: symmetric triangle, centroid 0.5
    assert kfuzz_exact(0.0, -1.0) == pytest.approx(0.5)
    assert RULES["P"]["PS"] == "B" and RULES["N"]["PS"] == "S"  # Table 2's asymmetry


def test_tuner_scales_inputs_and_saturates() -> None:
    tuner = FuzzyTuner(FuzzyScaling(s_scale=0.5, sdot_scale=5.0))
    assert tuner(0.25, -2.5) == pytest.approx(kfuzz_exact(0.5, -0.5))
    assert tuner(100.0, 0.0) == pytest.approx(kfuzz_exact(1.0, 0.0))
    assert tuner(float("nan"), 0.0) == 1.0
