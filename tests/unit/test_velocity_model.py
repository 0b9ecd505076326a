"""The model-aided velocity observer: its poles, and against the alpha-beta tracker on a
moving arm with a +-30 % wrong nominal model and 2^20-count encoders."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.core import AlphaBetaVelocity, ModelAidedVelocity, observer_gains
from plant_emulator.physics.arm import Plant, PlantConfig
from uwarm_common.arm_model import ArmParams


@pytest.mark.parametrize("r", [0.5, 0.8, 0.95])
def test_all_three_poles_at_r(r: float) -> None:
    k = np.array(observer_gains(r))
    f = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    closed = (np.eye(3) - np.outer(k, [1.0, 0.0, 0.0])) @ f
    assert np.allclose(np.poly(closed), np.poly([r, r, r]), atol=1e-12)
    # the known closed forms of the critically damped alpha-beta-gamma observer
    assert k[0] == pytest.approx(1 - r**3) and k[2] == pytest.approx((1 - r) ** 3)


def _run_both(steps: int = 3000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    arm = ArmParams(coulomb_smoothing=0.02)
    nominal = arm.scaled(m1=1.3, m2=1.3, cd1=1.3, cd2=1.3, added_mass_scale=0.7)
    cpr = 1 << 20
    plant = Plant(PlantConfig(model="paper", arm=arm), cpr)
    tau = [0.0, 0.0]
    ab = AlphaBetaVelocity(40.0, 1e-3)
    mo = ModelAidedVelocity(nominal, 15.0, 1e-3, tau)
    true, est_ab, est_mo = [], [], []
    for k in range(steps):
        c1, c2 = plant.encoder_counts()
        q1, q2 = c1 * 2 * math.pi / cpr, c2 * 2 * math.pi / cpr
        ab.update(q1, q2)
        mo.update(q1, q2)
        true.append(plant.x[2:4])
        est_ab.append(list(ab.velocity))
        est_mo.append(list(mo.velocity))
        t = k * 1e-3  # the torque the observer reads is the one held over the next period
        tau[0] = 20.0 + 8.0 * math.sin(2 * math.pi * 0.5 * t)
        tau[1] = 2.0 * math.sin(2 * math.pi * 0.7 * t)
        plant.advance(tau[0], tau[1])
    return np.array(true)[500:], np.array(est_ab)[500:], np.array(est_mo)[500:]


def test_model_observer_beats_alpha_beta_in_lag_and_in_noise() -> None:
    """Measured (this test's case): RMS velocity error 0.0023/0.0043 rad/s against the
    alpha-beta's 0.0136/0.0264; step-to-step noise of the error about 2-3x lower."""
    true, ab, mo = _run_both()
    rms_ab = np.sqrt(((ab - true) ** 2).mean(axis=0))
    rms_mo = np.sqrt(((mo - true) ** 2).mean(axis=0))
    assert np.all(rms_mo < rms_ab / 4), (rms_mo, rms_ab)
    noise_ab = np.abs(np.diff(ab - true, axis=0)).mean(axis=0)
    noise_mo = np.abs(np.diff(mo - true, axis=0)).mean(axis=0)
    assert np.all(noise_mo < noise_ab / 2), (noise_mo, noise_ab)


def test_reset_restarts_from_the_next_sample() -> None:
    tau = [1.0, 1.0]
    mo = ModelAidedVelocity(ArmParams(), 15.0, 1e-3, tau)
    mo.update(0.1, 0.2)
    mo.update(0.1001, 0.2001)
    mo.reset()
    mo.update(0.5, 0.6)
    assert mo.velocity == [0.0, 0.0] and mo.bias == [0.0, 0.0] and mo.position == [0.5, 0.6]


def test_bad_parameters_refused() -> None:
    with pytest.raises(ValueError):
        ModelAidedVelocity(ArmParams(), 0.0, 1e-3, [0.0, 0.0])


def test_operating_point_config_selects_the_observer() -> None:
    from pathlib import Path

    from controller.config import load_controller_config

    cfg = load_controller_config(Path(__file__).parents[2] / "configs" / "operating-point.toml")
    assert cfg.velocity_estimator == "model" and cfg.compensate_bias
    assert cfg.law.law == "sm_pidfc_exp" and cfg.law.lam == (15.0, 15.0)
    assert cfg.velocity_start_bandwidth_hz == 30.0 and cfg.velocity_start_s == 0.2


def _latency_run(tell_the_observer: bool) -> float:
    """The plant applies each torque 0.4 ms (two of five substeps) after its sample; the
    torque changes every period.  RMS velocity error of the observer (exact model)."""
    arm = ArmParams(coulomb_smoothing=0.02)
    cpr = 1 << 20
    plant = Plant(PlantConfig(model="paper", arm=arm), cpr)
    tau = [0.0, 0.0]
    mo = ModelAidedVelocity(arm, 15.0, 1e-3, tau)
    held = (0.0, 0.0)
    errors = []
    for k in range(3000):
        c1, c2 = plant.encoder_counts()
        mo.update(c1 * 2 * math.pi / cpr, c2 * 2 * math.pi / cpr, 1,
                  0.4 if tell_the_observer else 0.0)
        if k > 500:
            errors.append([mo.velocity[0] - plant.x[2], mo.velocity[1] - plant.x[3]])
        t = k * 1e-3
        tau[0] = 20.0 + 15.0 * math.sin(2 * math.pi * 3.0 * t)
        tau[1] = 4.0 * math.sin(2 * math.pi * 4.0 * t)
        for sub in range(5):
            if sub == 2:
                held = (tau[0], tau[1])
            plant.substep(held[0], held[1], 2e-4)
        plant.finish_period()
    return float(np.sqrt(np.mean(np.square(errors))))


def test_the_observer_told_the_command_latency_tracks_velocity_better() -> None:
    """Measured: RMS velocity error 1.8e-4 rad/s told (held_fraction 0.4), 4.6e-4 not told."""
    told, not_told = _latency_run(True), _latency_run(False)
    assert told < 0.6 * not_told, (told, not_told)
