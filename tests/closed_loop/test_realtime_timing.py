"""The real-time run's torque chattering comes from plant stalls the counter cannot see, and
the arrival clock removes it (uwarm_hil.simulation.timing reproduces the measured timing)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from controller.config import load_controller_config, with_model_error
from plant_emulator.physics.arm import PlantConfig
from uwarm_hil.simulation.metrics import tracking_metrics
from uwarm_hil.simulation.timing import RealtimeTiming, simulate_timing

DURATION = 5.0
OPERATING_POINT = Path(__file__).resolve().parents[2] / "configs" / "operating-point.toml"


def _tv(timing: RealtimeTiming, clock: bool) -> tuple[float, float]:
    base = load_controller_config(OPERATING_POINT)
    ctrl = replace(base, nominal=with_model_error(base.nominal, 0.3))
    plant = PlantConfig(model="cylinder")
    plant = replace(plant, current=replace(plant.current, speed=0.2))
    r = simulate_timing(ctrl, plant, DURATION, timing, use_arrival_clock=clock)
    m = tracking_metrics(r.t, r.q, r.qref, r.tau, ctrl.period)
    return m["percent_tracking_error"], m["chattering_tv_nm_per_s"]


def test_plant_stalls_chatter_with_the_counter_alone_not_with_the_arrival_clock() -> None:
    """Measured (5 s, cylinder, +-30 %, 0.2 m/s, configs/operating-point.toml): lockstep
    timing 0.152 % / 19.1 N m/s; 17 stalls, counter only 0.166 % / 80.9; arrival clock
    0.152 % / 19.6; every effect (latency, unused frames, stalls) with the clock 0.150 % /
    23.1."""
    ideal = RealtimeTiming(latency_substeps=0, unused_rate=0.0, stalls_per_s=0.0)
    stalls = RealtimeTiming(latency_substeps=0, unused_rate=0.0)
    e_ideal, tv_ideal = _tv(ideal, clock=False)
    e_counter, tv_counter = _tv(stalls, clock=False)
    e_clock, tv_clock = _tv(stalls, clock=True)
    assert tv_counter > 2.5 * tv_ideal, (tv_counter, tv_ideal)
    assert tv_clock < 1.1 * tv_ideal, (tv_clock, tv_ideal)
    assert e_clock < e_counter
    _, tv_all = _tv(RealtimeTiming(), clock=True)
    assert tv_all < 1.25 * tv_ideal, (tv_all, tv_ideal)


def _first_second(free_run_periods: int) -> tuple[float, float, float, float]:
    """Paper plant, +-30 %, 0.2 m/s, the operating point, only the free start of the real-time
    timing: (peak |e| [rad], torque TV [N m] in the first second, joint 2's velocity estimate
    and true velocity at the law's first step)."""
    base = load_controller_config(OPERATING_POINT)
    ctrl = replace(base, nominal=with_model_error(base.nominal, 0.3))
    plant = PlantConfig(model="paper")
    plant = replace(plant, current=replace(plant.current, speed=0.2))
    timing = RealtimeTiming(latency_substeps=0, unused_rate=0.0, stalls_per_s=0.0,
                            free_run_periods=free_run_periods)
    r = simulate_timing(ctrl, plant, 1.0, timing, use_arrival_clock=True, latency_aware=True)
    peak = float(np.abs(r.qref - r.q).max())
    tv = float(np.abs(np.diff(r.tau, axis=0)).sum())
    return peak, tv, float(r.qd[0, 1]), float(r.qd_true[0, 1])


@pytest.mark.parametrize("free_run_periods", [4, 10])
def test_an_arm_moving_before_enable_costs_the_first_second_nothing(free_run_periods) -> None:
    """The real-time plant runs free (zero torque) until the controller is ACTIVE: 3-5
    periods with `uwarm-hil run`'s auto-enable (the handshake), more on a loaded machine.
    Measured (1 s, against the start at rest: peak 3.81 mrad, TV 41.6 N m): with the estimate
    started at zero velocity on the first ACTIVE sample (before) 4 periods 3.38 mrad / 47.3,
    10 periods 2.92 / 63.1; following the arm from the first frame 2.90 / 42.1 and 2.22 /
    42.7."""
    rest_peak, rest_tv, _, _ = _first_second(0)
    peak, tv, qd, qd_true = _first_second(free_run_periods)
    assert tv < 1.05 * rest_tv, (tv, rest_tv)
    assert peak <= rest_peak
    assert abs(qd_true) > 0.04  # the arm did move before the law started ...
    assert abs(qd - qd_true) < 0.35 * abs(qd_true), (qd, qd_true)  # ... and the law knew
