"""Eq. 20-23 on hand-computed cases: surfaces, switches, saturation, anti-windup, monitor."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from controller.core import Workspace
from controller.laws import LawParams
from controller.laws import make_law as Law
from controller.laws.steps import kfuzz_exact
from uwarm_common.arm_model import ArmParams, terms

NOMINAL = ArmParams()
Q = (0.3, -0.2, 0.1, 0.05)


def _ref(e=(0.01, -0.02), ed=(0.1, 0.2), qdd=(0.5, -0.5)):
    q1, q2, qd1, qd2 = Q
    return [q1 + e[0], q2 + e[1], qd1 + ed[0], qd2 + ed[1], qdd[0], qdd[1]]


def _tau_eq(v1: float, v2: float) -> tuple[float, float]:
    t = terms(*Q, NOMINAL, "paper")
    return (t.m11 * v1 + t.m12 * v2 + t.c1 + t.d1 + t.h1 + t.f1,
            t.m12 * v1 + t.m22 * v2 + t.c2 + t.d2 + t.h2 + t.f2)


def test_smc_surface_and_sign_switch() -> None:
    p = LawParams(law="smc", lam=(10.0, 5.0), smc_gain=(3.0, 2.0))
    ws = Workspace()
    tau = Law(p, NOMINAL).step(ws, *Q, _ref(), 1e-3)
    s1, s2 = 0.1 + 10 * 0.01, 0.2 + 5 * -0.02  # s = e' + lam e
    assert ws.s == pytest.approx([s1, s2])
    teq = _tau_eq(0.5 + 10 * 0.1, -0.5 + 5 * 0.2)
    assert tau == pytest.approx([teq[0] + 3.0, teq[1] + 2.0])  # both s > 0


def test_pid_surface_uses_lambda2_half_lambda1_squared() -> None:
    p = LawParams(law="sm_pidfc_sign", lam=(4.0, 4.0))
    assert p.lam2 == (8.0, 8.0)
    law, ws = Law(p, NOMINAL), Workspace()
    ws.integral[:] = [0.05, -0.01]
    law.step(ws, *Q, _ref(), 1e-3)
    assert ws.s[0] == pytest.approx(0.1 + 4 * 0.01 + 8 * 0.05)
    assert ws.s[1] == pytest.approx(0.2 + 4 * -0.02 + 8 * -0.01)


@pytest.mark.parametrize("law", ["sm_pidfc_sign", "sm_pidfc_exp"])
def test_reaching_term_eq21(law) -> None:
    p = LawParams(law=law, lam=(4.0, 4.0), n1=(2.0, 1.0), n2=(10.0, 5.0), alpha=0.05)
    ws = Workspace()
    tau = Law(p, NOMINAL).step(ws, *Q, _ref(), 1e-3)
    lam2 = 8.0
    teq = _tau_eq(0.5 + 4 * 0.1 + lam2 * 0.01, -0.5 + 4 * 0.2 + lam2 * -0.02)
    for i in range(2):
        s = ws.s[i]
        kf = kfuzz_exact(s / p.fuzzy.s_scale, 0.0)  # first step: s' = 0
        assert ws.kfuzz[i] == pytest.approx(kf)
        sw = math.copysign(1.0, s)
        if law == "sm_pidfc_exp":
            sw *= math.exp(-p.alpha / abs(s))
        assert tau[i] == pytest.approx(teq[i] + p.n1[i] * kf * sw + p.n2[i] * kf * s)


@pytest.mark.parametrize("ed, expected_fraction", [(1e-3, 0.0), (5.0, math.exp(-0.1 / 5.0))])
def test_exp_switch_vanishes_at_the_surface_and_saturates_far_away(ed, expected_fraction):
    p = LawParams(law="sm_pidfc_exp", lam=(1.0, 1.0), n1=(1.0, 1.0), n2=(0.0, 0.0), alpha=0.1,
                  tau_max=(1e6, 1e6))
    ws = Workspace()
    tau = Law(p, NOMINAL).step(ws, *Q, _ref(e=(0, 0), ed=(ed, 0)), 1e-3)
    assert ws.s[0] == pytest.approx(ed)
    # |s| << alpha: exp(-100) ~ 0, no switching at all; |s| >> alpha: nearly the full gain
    assert tau[0] - ws.tau_eq[0] == pytest.approx(ws.kfuzz[0] * expected_fraction, abs=1e-12)


def test_torque_clamped_and_integral_frozen_while_saturated() -> None:
    p = LawParams(law="sm_pidfc_sign", tau_max=(1.0, 1.0), n1=(50.0, 50.0))
    law, ws = Law(p, NOMINAL), Workspace()
    for _ in range(10):
        tau = law.step(ws, *Q, _ref(), 1e-3)
    assert all(abs(t) <= 1.0 for t in tau)
    assert ws.saturated == [True, True]
    assert ws.integral == [0.0, 0.0]  # conditional integration: nothing accumulated
    free = Workspace()
    law2 = Law(replace(p, tau_max=(1e3, 1e3)), NOMINAL)
    for _ in range(10):
        law2.step(free, *Q, _ref(), 1e-3)
    assert free.integral[0] == pytest.approx(10 * 1e-3 * 0.01)


def test_integral_is_bounded() -> None:
    p = LawParams(law="sm_pidfc_exp", integral_limit=0.001, tau_max=(1e6, 1e6))
    law, ws = Law(p, NOMINAL), Workspace()
    for _ in range(1000):
        law.step(ws, *Q, _ref(e=(0.5, -0.5)), 1e-3)
    assert ws.integral == pytest.approx([0.001, -0.001])


def test_non_finite_input_gives_zero_torque_and_flag() -> None:
    law, ws = Law(LawParams(), NOMINAL), Workspace()
    tau = law.step(ws, math.nan, 0.0, 0.0, 0.0, _ref(), 1e-3)
    assert tau == [0.0, 0.0] and ws.non_finite


def test_lyapunov_monitor_counts_violations() -> None:
    p = LawParams(law="smc", lyapunov_band=0.0, sdot_filter_tau=0.0)
    law, ws = Law(p, NOMINAL), Workspace()
    # |s| growing: s s' > 0, every checked step violates Eq. 27
    for k in range(5):
        law.step(ws, *Q, _ref(e=(0.01 * (k + 1), 0.01 * (k + 1)), ed=(0, 0)), 1e-3)
    assert ws.lyapunov_checked == 8 and ws.lyapunov_violations == 8


def test_workspace_reset_is_in_place_and_complete() -> None:
    law, ws = Law(LawParams(), NOMINAL), Workspace()
    tau = law.step(ws, *Q, _ref(), 1e-3)
    law.step(ws, math.nan, 0.0, 0.0, 0.0, _ref(), 1e-3)
    ws.reset()
    fresh = Workspace()
    assert tau is ws.tau
    assert vars(ws) == vars(fresh)
