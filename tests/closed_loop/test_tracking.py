"""Closed loop in simulated time: each law tracks; tau_eq alone tracks with a perfect model;
runs repeat to the bit; the lockstep nodes over a bus reproduce the simulation exactly."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controller.config import ControllerConfig
from controller.laws import LAWS
from plant_emulator.node import PlantNodeConfig
from uwarm_common.arm_model import ArmParams
from uwarm_hil.experiments import experiment
from uwarm_hil.experiments.evaluation import metrics_of
from uwarm_hil.simulation.closed_loop import simulate
from uwarm_hil.simulation.inprocess import run_lockstep_virtual

DURATION = 5.0
# Bound on the percentage tracking error (RMS e / RMS reference motion) over 5 s, with
# +-20..50 % nominal model error (paper plant) or structural error (cylinder plant).
BOUND_PERCENT = 2.0


@pytest.mark.parametrize("plant", ["paper", "cylinder"])
@pytest.mark.parametrize("law", LAWS)
def test_each_law_tracks(plant, law) -> None:
    cfg = experiment.controller_config(plant, law)
    r = simulate(cfg, experiment.plant_config(plant), DURATION)
    m = metrics_of(r)
    print(f"{plant:8s} {law:14s} {m['percent_tracking_error']:.3f} %  max e "
          f"{max(m['max_error_rad']) * 1e3:.2f} mrad")
    assert m["percent_tracking_error"] < BOUND_PERCENT
    assert max(m["max_error_rad"]) < 0.02
    assert max(m["torque_peak_nm"]) <= 50.0


def test_tau_eq_alone_tracks_a_perfect_model() -> None:
    """No switching gain, no model error: the computed torque alone follows the reference.

    The start has a transient (q2d starts moving at 0.31 rad/s from rest), which the
    error dynamics e'' + lam1 e' + lam2 e = 0 removes in ~1 s.  Coulomb friction is smooth
    in both here: with the exact sign() the sampled compensation is wrong for part of a
    period at each reversal and the arm sticks (~9 mrad), a real effect, not a model error.
    """
    arm = ArmParams(coulomb_smoothing=0.02)
    base = experiment.controller_config("paper", "sm_pidfc_exp")
    law = replace(base.law, n1=(0.0, 0.0), n2=(0.0, 0.0))
    cfg = replace(base, law=law, nominal=arm)
    r = simulate(cfg, replace(experiment.plant_config("paper"), arm=arm), DURATION,
                 quantize_torque=False)
    e = r.trace[:, 5:7] - r.trace[:, 1:3]
    assert np.abs(e[1500:]).max() < 1e-4, np.abs(e[1500:]).max()
    # and the transient is exactly the designed error dynamics: with lam1 = 10, lam2 = 50,
    # e2(t) = (e2'(0) / 5) exp(-5 t) sin(5 t)
    lam1, lam2 = cfg.law.lam[1], cfg.law.lam2[1]
    sigma, omega = lam1 / 2, np.sqrt(lam2 - lam1**2 / 4)
    t = r.col("t")
    e2_dot0 = cfg.trajectory.amplitude2 * 2 * np.pi / cfg.trajectory.period
    predicted = e2_dot0 / omega * np.exp(-sigma * t) * np.sin(omega * t)
    assert np.abs(e[:, 1] - predicted).max() < 5e-4


def test_without_the_switching_term_model_error_shows() -> None:
    """The same feed-forward with the stated model error tracks far worse: the robust
    term is doing the work in the tracking tests above."""
    base = experiment.controller_config("paper", "sm_pidfc_exp")
    cfg = replace(base, law=replace(base.law, n1=(0.0, 0.0), n2=(0.0, 0.0)))
    m = metrics_of(simulate(cfg, experiment.plant_config("paper"), DURATION))
    with_law = metrics_of(simulate(base, experiment.plant_config("paper"), DURATION))
    assert m["percent_tracking_error"] > 3 * with_law["percent_tracking_error"]


def test_simulation_is_bit_for_bit_repeatable() -> None:
    cfg = experiment.controller_config("cylinder", "sm_pidfc_sign")
    a = simulate(cfg, experiment.plant_config("cylinder"), 2.0, measurement="encoder")
    b = simulate(cfg, experiment.plant_config("cylinder"), 2.0, measurement="encoder")
    assert np.array_equal(a.trace, b.trace)


def test_encoder_measurement_tracks_like_ideal() -> None:
    cfg = experiment.controller_config("cylinder", "sm_pidfc_exp")
    ideal = metrics_of(simulate(cfg, experiment.plant_config("cylinder"), DURATION))
    enc = metrics_of(simulate(cfg, experiment.plant_config("cylinder"), DURATION, "encoder"))
    assert enc["percent_tracking_error"] < 2 * ideal["percent_tracking_error"] + 0.1


@pytest.mark.parametrize("handshake_ms", [20.0, 1e-6])
def test_lockstep_nodes_on_virtual_bus_reproduce_the_simulation_exactly(
        handshake_ms: float) -> None:
    """The real node code (codec, state machine, handshake) over python-can's virtual bus
    gives the plant the very same torques, so the very same trajectory, as the simulation.
    1e-6 ms: the tripped plant re-sends its handshake frame at every poll, as it does when
    the controller stalls for 20 ms before its first answer (2 failures in 92 runs here)."""
    duration = 1.0
    ctrl = experiment.controller_config("cylinder", "sm_pidfc_exp", base=ControllerConfig())
    plant = PlantNodeConfig(plant=experiment.plant_config("cylinder"), handshake_ms=handshake_ms)
    cnode, pnode = run_lockstep_virtual(ctrl, plant, duration)
    sim = simulate(ctrl, plant.plant, duration, measurement="encoder")
    log = pnode.log.table()
    assert len(log) == round(duration * 1000)
    # plant log columns: t, step, q1, q2, qd1, qd2, tau1, tau2 ; sim: t, q1, q2, qd1, qd2, ..
    assert np.array_equal(log[:, 2:6], sim.trace[:, 1:5])
    assert np.array_equal(log[:, 6:8], sim.trace[:, 7:9])
    assert cnode.timing.rows == cnode.runner.cycles  # one timing row per cycle
    rx = cnode.hw.rx_feedback
    assert sum(rx.rejected) == 0 and rx.lost == 0
