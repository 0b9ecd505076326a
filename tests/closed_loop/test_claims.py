"""The claims RESULTS.md makes, each on a short deterministic run (simulated time).

Thresholds are loose on purpose (a factor of 2-10 from the measured values, which are in
the comments); each test fails if the claim it guards turns around.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from controller.config import ControllerConfig, with_model_error
from controller.laws import LawParams
from plant_emulator.physics.arm import PlantConfig
from plant_emulator.physics.current import CurrentConfig
from uwarm_common.arm_model import ArmParams
from uwarm_hil.experiments import experiment
from uwarm_hil.experiments.evaluation import metrics_of
from uwarm_hil.experiments.gains import scaled_gains
from uwarm_hil.simulation.closed_loop import Measurement, SimResult, simulate


def _tv_after(r: SimResult, t0: float) -> float:
    """Torque total variation per second after t0 (past the start transient) [N m/s]."""
    tau = r.trace[r.col("t") >= t0, 7:9]
    return float(np.abs(np.diff(tau, axis=0)).sum() / (len(tau) * r.period))


def _paper_case(law: str, scale: float, duration: float,
                measurement: Measurement = "ideal") -> SimResult:
    return simulate(experiment.controller_config("paper", law, scale),
                    experiment.plant_config("paper"), duration, measurement)


def test_conventional_smc_chatters_at_the_sampling_rate_and_the_exp_law_does_not() -> None:
    """Default gains, ideal sensing (20 s: SMC 17,323 N m/s, 94 % of the torque power above
    50 Hz; exp 2.8 N m/s, 0.0 %)."""
    smc = metrics_of(_paper_case("smc", 1.0, 3.0))
    exp = metrics_of(_paper_case("sm_pidfc_exp", 1.0, 3.0))
    assert smc["chattering_tv_nm_per_s"] > 3000 and smc["torque_hf_power_fraction"] > 0.5
    assert exp["chattering_tv_nm_per_s"] < 20 and exp["torque_hf_power_fraction"] < 0.01


def test_the_ideal_sensing_front_breaks_on_the_encoder_path() -> None:
    """exp x4: smooth with ideal q, q' but chattering on encoder counts + alpha-beta."""
    ideal = _tv_after(_paper_case("sm_pidfc_exp", 4.0, 3.0), 1.0)
    encoder = _tv_after(_paper_case("sm_pidfc_exp", 4.0, 3.0, "encoder"), 1.0)
    assert ideal < 20 and encoder > 10 * ideal, (ideal, encoder)


def _operating_case(estimator: str, bandwidth: float, duration: float, scale: float = 4.0,
                    compensate_bias: bool = False) -> SimResult:
    law = scaled_gains(LawParams(), "sm_pidfc_exp", scale)
    ctrl = ControllerConfig(law=law, velocity_estimator=estimator,
                            velocity_bandwidth_hz=bandwidth, compensate_bias=compensate_bias,
                            nominal=with_model_error(ArmParams(coulomb_smoothing=0.02), 0.3))
    plant = PlantConfig(model="cylinder", current=CurrentConfig(speed=0.2))
    return simulate(ctrl, plant, duration, "encoder")


def test_model_aided_observer_removes_most_of_the_encoder_path_chattering() -> None:
    """Cylinder plant, +-30 % model error, 0.2 m/s current, exp x4 (10 s: alpha-beta 40 Hz
    1.95 % at 16,833 N m/s; model observer 15 Hz 0.183 % at 28.7 N m/s)."""
    ab = _operating_case("alpha_beta", 40.0, 3.0)
    mo = _operating_case("model", 15.0, 3.0)
    assert _tv_after(mo, 1.0) < _tv_after(ab, 1.0) / 10
    assert metrics_of(mo)["percent_tracking_error"] < metrics_of(ab)["percent_tracking_error"]


def test_cancelling_the_observer_bias_cuts_the_error() -> None:
    """Same case, exp x1, model observer 15 Hz (10 s: 0.931 % without, 0.188 % with)."""
    without = metrics_of(_operating_case("model", 15.0, 3.0, 1.0))
    with_dob = metrics_of(_operating_case("model", 15.0, 3.0, 1.0, compensate_bias=True))
    assert with_dob["percent_tracking_error"] < 0.6 * without["percent_tracking_error"]


def test_paper_table_shape_needs_a_baseline_gain_below_the_bound() -> None:
    """x0.55 of the procedure's gains (0.83 x the model-error bound): the SMC (no integral,
    no position term in its tau_eq) loses the reference; the PID-surface laws do not."""
    smc = metrics_of(_paper_case("smc", 0.55, 5.0))["percent_tracking_error"]
    sign = metrics_of(_paper_case("sm_pidfc_sign", 0.55, 5.0))["percent_tracking_error"]
    exp = metrics_of(_paper_case("sm_pidfc_exp", 0.55, 5.0))["percent_tracking_error"]
    full = metrics_of(_paper_case("smc", 1.0, 5.0))["percent_tracking_error"]
    assert smc > 5 * exp and smc > 5 * full, (smc, exp, full)
    # the paper's 2 % vs 0.8 % between sign and exp does not come out: they are level
    assert abs(sign - exp) < 0.2 * exp, (sign, exp)


def test_fixed_kfuzz_law_runs_and_tracks() -> None:
    p = replace(experiment.default_law_params("sm_pidfc_exp"), law="sm_pidfc_fixed")
    cfg = replace(experiment.controller_config("paper", "sm_pidfc_exp"), law=p)
    m = metrics_of(simulate(cfg, experiment.plant_config("paper"), 3.0))
    assert m["percent_tracking_error"] < 2.0


def _tuned(law: str, plant: str, model_error: float | None) -> SimResult:
    """The compare command's ideal-sensing pick for both SM-PIDFC exp laws: x8, lam 30,
    alpha 0.08 (see RESULTS.md)."""
    from uwarm_hil.experiments.evaluation import Case

    p = replace(scaled_gains(experiment.default_law_params(law), law, 8.0), lam=(30.0, 30.0),
                alpha=0.08)
    case = Case("claim", plant, model_error)  # type: ignore[arg-type]
    ctrl = replace(ControllerConfig(), law=p, nominal=case.nominal())
    return simulate(ctrl, PlantConfig(model=case.plant), 3.0)


def test_the_tuner_buys_robust_smoothness_not_accuracy() -> None:
    """Ideal sensing, tuned x8: on the design case kfuzz = 0.5 tracks at least as well as
    the fuzzy tuner (10 s: 0.025 % vs 0.030 %); on the cylinder plant with +-30 % error the
    constant gain chatters (943 N m/s) where the tuned law stays smooth (14.5 N m/s)."""
    fixed = metrics_of(_tuned("sm_pidfc_fixed", "paper", None))["percent_tracking_error"]
    fuzzy = metrics_of(_tuned("sm_pidfc_exp", "paper", None))["percent_tracking_error"]
    assert fixed <= fuzzy * 1.05, (fixed, fuzzy)
    tv_fixed = _tv_after(_tuned("sm_pidfc_fixed", "cylinder", 0.3), 1.0)
    tv_fuzzy = _tv_after(_tuned("sm_pidfc_exp", "cylinder", 0.3), 1.0)
    assert tv_fixed > 10 * tv_fuzzy, (tv_fixed, tv_fuzzy)
