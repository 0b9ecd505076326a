"""Anti-windup sees the bias cancellation: the integral freezes when tau_law - M^ b saturates.

Before, the core subtracted M^ b after the law had clamped its torque and decided whether to
integrate, so a bias term that drove the joint into its limit left the integral running.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from controller.core import ControllerCore, Workspace
from controller.laws import LawParams, make_law
from controller.trajectory import Trajectory
from uwarm_common.arm_model import ArmParams, terms

# q = q' = 0, e = (0.01, -0.005), e' = (0.1, -0.02): s = (0.2, -0.07) at lam = 10
REF = [0.01, -0.005, 0.1, -0.02, 0.0, 0.0]
DT = 1e-3
PARAMS = LawParams(law="sm_pidfc_fixed", lam=(10.0, 10.0), alpha=0.08, kfuzz_fixed=0.5)


def _step(bias_torque: tuple[float, float]) -> Workspace:
    ws = Workspace()
    ws.bias_torque[0], ws.bias_torque[1] = bias_torque
    make_law(PARAMS, ArmParams()).step(ws, 0.0, 0.0, 0.0, 0.0, list(REF), DT)
    return ws


def test_without_bias_the_integral_runs() -> None:
    ws = _step((0.0, 0.0))
    assert not any(ws.saturated)
    # one period of e: (0.01, -0.005) * 1 ms
    assert ws.integral == pytest.approx([1e-5, -5e-6], abs=1e-18)


def test_a_bias_term_that_saturates_the_joint_freezes_its_integral() -> None:
    unbiased = _step((0.0, 0.0))
    # tau_law on joint 1 is ~19 N m; subtracting -40 N m puts it at ~59, beyond the 50 limit
    ws = _step((-40.0, 0.0))
    assert ws.tau[0] == 50.0 and ws.saturated[0]
    assert ws.integral[0] == 0.0  # frozen
    assert ws.integral[1] == pytest.approx(-5e-6, abs=1e-18)  # joint 2 not saturated: runs
    assert unbiased.tau[0] + 40.0 > 50.0  # the limit was crossed by the bias term alone
    assert unbiased.tau[0] < 50.0


def test_an_unsaturated_bias_term_is_subtracted_exactly() -> None:
    unbiased = _step((0.0, 0.0))
    ws = _step((3.0, -1.5))
    assert ws.tau == pytest.approx([unbiased.tau[0] - 3.0, unbiased.tau[1] + 1.5], abs=1e-12)
    assert ws.integral == unbiased.integral


def test_the_core_hands_the_observers_bias_to_the_law_before_it_clamps() -> None:
    nominal = ArmParams(coulomb_smoothing=0.02)
    core = ControllerCore(replace(PARAMS, law="sm_pidfc_exp"), nominal, Trajectory(), DT,
                          2**20, 8.0, "model", compensate_bias=True)
    core.from_counts(0.0, 0, 0)  # the observer starts here
    core.from_counts(DT, 0, 0)
    integral_before = list(core.ws.integral)
    core.velocity.bias[0] = -200.0  # rad/s^2: M^ b ~ -600 N m on joint 1
    core.from_counts(2 * DT, 0, 0)
    bias = core.velocity.bias  # after this sample's update
    t = terms(0.0, 0.0, 0.0, 0.0, nominal, "paper")
    assert core.ws.bias_torque == pytest.approx(
        [t.m11 * bias[0] + t.m12 * bias[1], t.m12 * bias[0] + t.m22 * bias[1]], rel=1e-12)
    assert core.ws.tau[0] == 50.0 and core.ws.saturated[0]
    assert core.ws.integral[0] == integral_before[0]
