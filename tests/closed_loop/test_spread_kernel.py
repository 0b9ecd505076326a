"""The spread kernel (``uwarm_hil.experiments.spread``) against the ordinary simulation, scenario by
scenario: every law, every reference shape, the three estimator options, both plant
structures, a drawn plant with a Gauss-Markov current.  The torque trace must be the same to
the bit (the TV and the HF fraction are computed from it by the same function, so they are
equal only if every torque is), and so must the max |e| and the Eq. 27 counts; the error %
may differ in the last digits only (summation order).  Cost: 4.2 s of scalar simulation, plus
the kernel's compile on a cold numba cache (~15-40 s, once).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from uwarm_hil.experiments.evaluation import metrics_of
from uwarm_hil.experiments.spread import draws as D
from uwarm_hil.experiments.spread.campaign import scenario
from uwarm_hil.experiments.spread.laws import ESTIMATORS, LAWS, TUNED_WITH, law_params
from uwarm_hil.experiments.spread.references import CHIRP, STEPS, ShapedTrajectory, shape_reference
from uwarm_hil.experiments.spread.run import simulate_spread
from uwarm_hil.simulation.batch import jit

pytestmark = pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed")

DURATION = 0.6
KNOBS = {"gain": 2.0, "lam": 12.0, "n2_over_n1": 2.0, "s_scale": 0.5, "sdot_scale": 5.0,
         "alpha": 0.05, "phi": 0.3}


def _scenarios():
    rows = D.draw(8, 3, DURATION)
    out = []
    for i, law in enumerate(LAWS):  # each law on a drawn plant, current and reference
        knobs = {k: KNOBS[k] for k in ("gain", "lam", "n2_over_n1", "s_scale", "sdot_scale",
                                         "alpha", "phi")}
        out.append(scenario(rows[i], law_params(law, knobs)))
    for i, est in enumerate(e for e in ESTIMATORS if e != TUNED_WITH):  # the ablation's
        out.append(scenario(rows[5 + i], law_params("sm_pidfc_exp", KNOBS), est))
    return rows, out


def test_the_draws_cover_what_the_test_claims() -> None:
    rows, scen = _scenarios()
    assert {r["plant"] for r in rows} == {"cylinder", "paper"}
    assert {r["reference"] for r in rows} >= {"paper", "chirp", "steps"}
    assert any(r["gm_sigma"] > 0 for r in rows)
    assert {s.ctrl.law.law for s in scen} == set(LAWS)


def test_every_scenario_is_the_scalar_simulation() -> None:
    _, scen = _scenarios()
    fast = simulate_spread(scen, DURATION)
    for s, f in zip(scen, fast, strict=True):
        m = metrics_of(s.simulate(DURATION))
        for key in ("chattering_tv_nm_per_s", "torque_hf_power_fraction", "torque_peak_nm",
                    "max_error_rad", "lyapunov_checked", "lyapunov_violations"):
            assert f[key] == m[key], (s.ctrl.law.law, key)
        assert f["percent_tracking_error"] == pytest.approx(m["percent_tracking_error"],
                                                            rel=1e-12)


def test_shaped_references_are_continuous_and_their_derivatives_agree() -> None:
    # q_d' and q_d'' are the derivatives of q_d (central differences), for chirp and steps
    import numpy as np

    for shape, p in ((CHIRP, (0.4, -0.3, 0.05, 0.3, 10.0)), (STEPS, (0.3, 0.2, 2.0, 0.9, 0.0))):
        prm = np.array(p)
        h = 1e-5
        for t in np.linspace(0.01, 9.9, 137):
            r0, rp, rm = (np.array(shape_reference(shape, prm, x)) for x in (t, t + h, t - h))
            assert np.allclose((rp[:2] - rm[:2]) / (2 * h), r0[2:4], atol=1e-5)
            assert np.allclose((rp[2:4] - rm[2:4]) / (2 * h), r0[4:6], atol=1e-3)
    traj = ShapedTrajectory(shape=STEPS, params=(0.3, 0.2, 2.0, 0.9, 0.0))
    out = [9.0] * 6
    traj.sample(0.0, out)
    assert out == [0.0] * 6  # from rest at q = 0
    with pytest.raises(ValueError, match="shape"):
        ShapedTrajectory(shape=7)
    assert replace(traj, shape=CHIRP).shape == CHIRP


def test_the_spread_draws_every_parameter_on_both_sides_of_the_nominal() -> None:
    rows = D.draw(400, 2025, 10.0)
    assert D.draw(3, 2025, 10.0) == rows[:3]  # row k depends on (seed, k) only
    for name in D.DYNAMIC:  # buoyancy included
        values = [r[name] for r in rows]
        assert min(values) >= 0.7 and max(values) <= 1.3
        assert sum(v < 1.0 for v in values) > 150 and sum(v > 1.0 for v in values) > 150
    plant = D.plant_of(rows[0])
    assert plant.arm.buoyancy_scale == rows[0]["buoyancy_scale"]
    assert D.nominal().buoyancy_scale == 1.0 and D.nominal().m1 == 5.0  # Table 1
    assert {r["reference"] for r in rows} == set(D.REFERENCES)


def test_buoyancy_scale_moves_only_the_weight_terms() -> None:
    from uwarm_common.arm_model import ArmParams

    a, b = ArmParams().coefficients, ArmParams(buoyancy_scale=1.3).coefficients
    moved = {f for f in a.__dataclass_fields__ if getattr(a, f) != getattr(b, f)}
    assert moved == {"p_g1", "p_g2", "c_g1a", "c_g2"}
    w2 = ArmParams().m2 - 1.3 * ArmParams().displaced2  # link 2 is buoyant: w2 < 0
    assert b.p_g2 == pytest.approx(w2 * 0.4 * 9.81)


def test_the_spread_circle_is_the_paper_reference_to_the_bit() -> None:
    """The spread's three-shape function (standalone numba) keeps its own circle; it must be
    ``laws.steps.reference`` (the node's and the batch's) bit for bit, or a draw's circle
    would not be the reference the node tracks."""
    import numpy as np

    from controller.laws.steps import reference
    from controller.trajectory import Trajectory
    from uwarm_hil.experiments.spread.references import CIRCLE

    for a1, a2, period in ((0.5, 0.5, 10.0), (0.8, -0.4, 6.0), (0.05, 1.3, 2.5)):
        c = Trajectory(a1, a2, period).coefficients()
        assert c is not None
        out = [0.0] * 6
        for t in np.linspace(0.0, 30.0, 3001):
            reference(*c, float(t), out)
            got = shape_reference(CIRCLE, np.array([a1, a2, period, 0.0, 0.0]), float(t))
            assert [x.hex() for x in got] == [x.hex() for x in out], (a1, a2, period, t)
