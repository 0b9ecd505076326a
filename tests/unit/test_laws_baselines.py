"""The two fair baselines on hand-computed cases: boundary-layer SMC and fixed-kfuzz SM-PIDFC."""

from __future__ import annotations

import math

import pytest

from controller.core import Workspace
from controller.laws import LawParams, make_law, wire_id
from uwarm_common.arm_model import ArmParams, terms
from uwarm_common.codec import load_codec
from uwarm_common.config import ConfigError
from uwarm_common.protocol import check_law_tables, check_protocol

NOMINAL = ArmParams()
Q = (0.3, -0.2, 0.1, 0.05)


def _ref(e: tuple[float, float], ed: tuple[float, float]) -> list[float]:
    q1, q2, qd1, qd2 = Q
    return [q1 + e[0], q2 + e[1], qd1 + ed[0], qd2 + ed[1], 0.5, -0.5]


def _tau_eq(v1: float, v2: float) -> tuple[float, float]:
    t = terms(*Q, NOMINAL, "paper")
    return (t.m11 * v1 + t.m12 * v2 + t.c1 + t.d1 + t.h1 + t.f1,
            t.m12 * v1 + t.m22 * v2 + t.c2 + t.d2 + t.h2 + t.f2)


def test_boundary_smc_is_linear_inside_the_layer_and_saturated_outside() -> None:
    p = LawParams(law="smc_boundary", lam=(10.0, 10.0), smc_gain=(4.0, 2.0), phi=0.1)
    ws = Workspace()
    # joint 1: s = 0.01 + 10 * 0.002 = 0.03 (inside, sat = 0.3);
    # joint 2: s = -0.2 + 10 * -0.01 = -0.3 (outside, sat = -1)
    tau = make_law(p, NOMINAL).step(ws, *Q, _ref((0.002, -0.01), (0.01, -0.2)), 1e-3)
    assert ws.s == pytest.approx([0.03, -0.3])
    teq = _tau_eq(0.5 + 10 * 0.01, -0.5 + 10 * -0.2)
    assert tau == pytest.approx([teq[0] + 4.0 * 0.3, teq[1] - 2.0])


def test_boundary_smc_equals_sign_smc_outside_the_layer() -> None:
    ref = _ref((0.05, -0.05), (0.2, -0.3))  # |s| >= 0.7 on both joints
    a = make_law(LawParams(law="smc_boundary", phi=0.05), NOMINAL).step(Workspace(), *Q, ref,
                                                                        1e-3)
    b = make_law(LawParams(law="smc"), NOMINAL).step(Workspace(), *Q, ref, 1e-3)
    assert a == b


def test_fixed_kfuzz_law_is_the_exp_law_with_a_constant_gain() -> None:
    p = LawParams(law="sm_pidfc_fixed", lam=(4.0, 4.0), n1=(2.0, 1.0), n2=(10.0, 5.0),
                  alpha=0.05, kfuzz_fixed=0.3)
    ws = Workspace()
    law = make_law(p, NOMINAL)
    for _ in range(3):  # s' no longer zero after the first step: the gain must not move
        tau = law.step(ws, *Q, _ref((0.01, -0.02), (0.1, 0.2)), 1e-3)
    assert ws.kfuzz == [0.3, 0.3]
    for i in range(2):
        s = ws.s[i]
        sw = math.copysign(math.exp(-0.05 / abs(s)), s)
        assert tau[i] == pytest.approx(ws.tau_eq[i] + p.n1[i] * 0.3 * sw + p.n2[i] * 0.3 * s)


def test_new_laws_have_wire_ids_3_and_4_in_the_dbc() -> None:
    assert (wire_id("smc"), wire_id("sm_pidfc_sign"), wire_id("sm_pidfc_exp")) == (0, 1, 2)
    assert (wire_id("smc_boundary"), wire_id("sm_pidfc_fixed")) == (3, 4)
    codec = load_codec()
    check_law_tables(codec)
    check_protocol(codec)


@pytest.mark.parametrize("bad", [{"phi": 0.0}, {"phi": -1.0}, {"kfuzz_fixed": 1.5}])
def test_bad_baseline_parameters_refused(bad) -> None:
    with pytest.raises((ConfigError, ValueError)):
        LawParams(**bad)
