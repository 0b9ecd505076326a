"""The quantities RESULTS.md reports, on series small enough to compute by hand.

Every expected number is derived in the comment next to it, from the definitions in
RESULTS.md ("Percentage of tracking error = 100 RMS(e) / RMS(q_d - mean q_d), both joints
pooled"; torque TV = sum over joints of sum |tau_k+1 - tau_k| / T) -- never by calling the
code's own helpers.  Halving TV, dropping the mean removal or pooling the mean over both
joints fails here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from uwarm_hil.simulation.metrics import torque_metrics, tracking_metrics

PERIOD = 0.1  # [s]; four samples -> T = n * period = 0.4 s

# joint 1 steps 0 -> 1 -> -1 -> -1, joint 2 0 -> 0 -> 2 -> 2 [N m]
TAU = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 2.0], [-1.0, 2.0]])

# reference: joint 1 alternates 1, 3 (mean 2, deviations +-1); joint 2 is 0, 0, 2, 2 (mean 1,
# deviations +-1)
QD_REF = np.array([[1.0, 0.0], [3.0, 0.0], [1.0, 2.0], [3.0, 2.0]])
# error e = q_d - q: joint 1 +-0.01, joint 2 0.02, 0, 0.02, 0
ERROR = np.array([[0.01, 0.02], [-0.01, 0.0], [0.01, 0.02], [-0.01, 0.0]])


def _metrics() -> dict:
    t = PERIOD * np.arange(4)
    return tracking_metrics(t, QD_REF - ERROR, QD_REF, TAU, PERIOD)


def test_torque_total_variation_by_hand() -> None:
    # |dtau| joint 1: 1 + 2 + 0 = 3; joint 2: 0 + 2 + 0 = 2; sum 5 N m over T = 0.4 s
    # -> 12.5 N m/s
    assert torque_metrics(TAU, PERIOD)["chattering_tv_nm_per_s"] == pytest.approx(12.5,
                                                                                 rel=1e-12)


def test_torque_total_variation_of_a_constant_torque_is_zero() -> None:
    assert torque_metrics(np.full((50, 2), 7.0), 1e-3)["chattering_tv_nm_per_s"] == 0.0


def test_torque_total_variation_of_a_sampled_square_wave() -> None:
    # joint 1 flips +-3 N m every period for 1 s at 1 kHz: 999 steps of 6 N m = 5994 N m over
    # T = 1000 * 1 ms = 1 s; joint 2 constant -> 5994 N m/s
    tau = np.zeros((1000, 2))
    tau[:, 0] = 3.0 * (-1.0) ** np.arange(1000)
    tau[:, 1] = -4.0
    assert torque_metrics(tau, 1e-3)["chattering_tv_nm_per_s"] == pytest.approx(5994.0,
                                                                                rel=1e-12)


def test_percent_tracking_error_by_hand() -> None:
    # e1^2 + e2^2 per sample: 5e-4, 1e-4, 5e-4, 1e-4 -> mean 3e-4, RMS(e) = sqrt(3e-4).
    # Mean-removed reference: (+-1)^2 + (+-1)^2 = 2 every sample -> RMS = sqrt(2).
    # 100 sqrt(3e-4) / sqrt(2) = 100 sqrt(1.5e-4) = 1.2247448713915890 %
    assert _metrics()["percent_tracking_error"] == pytest.approx(1.2247448713915890, rel=1e-12)


def test_percent_tracking_error_removes_each_joints_mean() -> None:
    # Without the mean removal the yardstick would be sqrt(mean(q1d^2 + q2d^2))
    # = sqrt((1 + 9 + 1 + 9)/4 + (0 + 0 + 4 + 4)/4) = sqrt(7): 100 sqrt(3e-4 / 7) = 0.6547 %.
    # With one mean (1.5) over both joints: deviations (-.5, 1.5, -.5, 1.5) and
    # (-1.5, -1.5, .5, .5), mean square 1.25 + 1.25 = 2.5: 100 sqrt(3e-4 / 2.5) = 1.0954 %.
    value = _metrics()["percent_tracking_error"]
    assert value != pytest.approx(100.0 * math.sqrt(3e-4 / 7.0), rel=1e-3)
    assert value != pytest.approx(100.0 * math.sqrt(3e-4 / 2.5), rel=1e-3)
    # an offset added to the whole reference (and the arm) changes nothing
    t = PERIOD * np.arange(4)
    shifted = tracking_metrics(t, QD_REF + 5.0 - ERROR, QD_REF + 5.0, TAU, PERIOD)
    assert shifted["percent_tracking_error"] == pytest.approx(value, rel=1e-12)


def test_per_joint_rms_and_max_error_by_hand() -> None:
    m = _metrics()
    # joint 1: |e| = 0.01 throughout; joint 2: 0.02 half the time -> RMS sqrt(2e-4)
    assert m["rms_error_rad"] == pytest.approx([0.01, math.sqrt(2e-4)], rel=1e-12)
    assert m["max_error_rad"] == pytest.approx([0.01, 0.02], rel=1e-12)


# Steady state: samples at t >= 2 s.  With a 0.5 s period, samples 4..7 (t = 2.0 .. 3.5 s).
STEADY_PERIOD = 0.5
STEADY_TAU = np.array([[0.0, 0.0], [10.0, 0.0], [-10.0, 0.0], [10.0, 0.0],
                       [1.0, 0.0], [2.0, 0.0], [1.0, 3.0], [2.0, 3.0]])


def test_steady_state_total_variation_by_hand() -> None:
    m = torque_metrics(STEADY_TAU, STEADY_PERIOD)
    # whole run: joint 1 10 + 20 + 20 + 9 + 1 + 1 + 1 = 62, joint 2 3; 65 N m / 4 s = 16.25
    assert m["chattering_tv_nm_per_s"] == pytest.approx(16.25, rel=1e-12)
    # t >= 2 s: joint 1 (1, 2, 1, 2) 3 N m, joint 2 (0, 0, 3, 3) 3 N m; 6 N m / (4 * 0.5 s)
    # = 3 N m/s (the 9 N m step into the window belongs to the start)
    assert m["chattering_tv_steady_nm_per_s"] == pytest.approx(3.0, rel=1e-12)


def test_steady_state_max_error_by_hand() -> None:
    t = STEADY_PERIOD * np.arange(8)
    ref = np.stack([np.sin(t), np.cos(t)], axis=1)  # any motion: only e = ref - q counts
    e = np.array([[0.5, 0.0], [-0.2, 0.1], [0.0, 0.0], [0.0, 0.0],
                  [0.01, -0.002], [-0.03, 0.0], [0.0, 0.004], [0.0, 0.0]])
    m = tracking_metrics(t, ref - e, ref, STEADY_TAU, STEADY_PERIOD)
    assert m["max_error_rad"] == pytest.approx([0.5, 0.1], rel=1e-12)
    assert m["max_error_steady_rad"] == pytest.approx([0.03, 0.004], rel=1e-12)


def test_a_run_that_ends_before_the_steady_state_has_none() -> None:
    # 5 samples of 0.5 s: only t = 2.0 s is >= 2 s, no step to measure
    m = torque_metrics(STEADY_TAU[:5], STEADY_PERIOD)
    assert m["chattering_tv_steady_nm_per_s"] is None
    assert m["chattering_tv_nm_per_s"] == pytest.approx(59.0 / 2.5, rel=1e-12)
