"""The arm model's terms at hand-picked states against Table 1 and Eq. 5-13 retyped here.

Every number below is typed from the paper (Table 1; Eq. 5 with M22 = l2^2 mT2, Eq. 6, 7,
10, 11-13; Eq. 8 read as strip theory with a moment arm, see docs/paper-errata.md E6) and
evaluated in the test with its own formulas and a brute-force quadrature; nothing is read
back from ``ArmParams``.  A changed drag coefficient, swapped viscous coefficients, scaled Coulomb
friction or a changed mass fails here, which the Lagrangian test (built from the code's own
parameters) cannot notice.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from uwarm_common.arm_model import MODELS, ArmParams, terms

# Table 1, typed from the paper.
L1, L2 = 0.5, 0.4  # m
R1, R2 = 0.04, 0.04  # m
DIA1, DIA2 = 0.08, 0.08  # m
RHO = 1025.0  # kg/m^3
D1, D2 = 1.1, 1.1  # drag coefficients
KC1, KC2 = 0.2, 0.5  # Coulomb
KV1, KV2 = 0.3, 0.5  # viscous
M1, M2 = 5.0, 2.0  # kg
G = 9.81

# Hand-picked states (q1, q2, q1', q2'): both speed signs, a sign change of link 2's
# normal velocity inside the link (third), joint 1 at rest (fourth).
STATES = [(0.3, -0.4, 0.7, -1.1), (-1.2, 0.9, -0.5, 0.8), (0.1, 0.2, 1.5, -2.5),
          (0.6, 1.3, 0.0, 1.7)]


def _sign(x: float) -> float:
    return (x > 0) - (x < 0)


def _mass_terms(q2: float) -> tuple[float, float, float]:
    """Eq. 5 (M22 fixed) with Eq. 7: m_Ai = pi rho r_i^2 l_i, m_Ti = m_i + m_Ai."""
    mt1 = M1 + math.pi * RHO * R1**2 * L1
    mt2 = M2 + math.pi * RHO * R2**2 * L2
    c2 = math.cos(q2)
    m11 = L2**2 * mt2 + 2 * L1 * L2 * mt2 * c2 + L1**2 * (mt1 + mt2)
    m12 = L2**2 * mt2 + L1 * L2 * mt2 * c2
    return m11, m12, L2**2 * mt2


def _drag(q2: float, qd1: float, qd2: float) -> tuple[float, float]:
    """rho/2 d dia v_n |v_n| per metre on each link, moments about the joints, by midpoint
    quadrature (no closed form): link 1 v_n = x q1', link 2 v_n = l1 cos q2 q1' + x q12'."""
    n = 200_000
    x1 = (np.arange(n) + 0.5) * L1 / n
    x2 = (np.arange(n) + 0.5) * L2 / n
    f1 = RHO / 2 * D1 * DIA1 * (x1 * qd1) * np.abs(x1 * qd1)
    v2 = L1 * math.cos(q2) * qd1 + x2 * (qd1 + qd2)
    f2 = RHO / 2 * D2 * DIA2 * v2 * np.abs(v2)
    # virtual power: d v_n / d q1' is x on link 1 and l1 cos q2 + x on link 2
    tau1 = np.sum(x1 * f1) * L1 / n + np.sum((L1 * math.cos(q2) + x2) * f2) * L2 / n
    tau2 = np.sum(x2 * f2) * L2 / n
    return float(tau1), float(tau2)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("state", STATES)
def test_friction_is_eq_11_to_13_with_table1(model, state) -> None:
    q1, q2, qd1, qd2 = state
    t = terms(q1, q2, qd1, qd2, ArmParams(), model)
    assert t.f1 == pytest.approx(KV1 * qd1 + KC1 * _sign(qd1), abs=1e-12)
    assert t.f2 == pytest.approx(KV2 * qd2 + KC2 * _sign(qd2), abs=1e-12)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("state", STATES)
def test_drag_is_strip_theory_with_table1(model, state) -> None:
    q1, q2, qd1, qd2 = state
    t = terms(q1, q2, qd1, qd2, ArmParams(), model)
    d1, d2 = _drag(q2, qd1, qd2)
    assert t.d1 == pytest.approx(d1, rel=1e-6, abs=1e-9)
    assert t.d2 == pytest.approx(d2, rel=1e-6, abs=1e-9)


def test_link1_drag_by_hand() -> None:
    """q2 = pi/2 and q2' = -q1': link 2 does not move normal to itself (v_n = 0), so only
    link 1 drags: rho/2 d1 dia1 q1'|q1'| l1^4 / 4 = 45.1 * 0.015625 * 4 = 2.81875 N m."""
    t = terms(0.0, math.pi / 2, 2.0, -2.0, ArmParams(), "paper")
    assert t.d1 == pytest.approx(2.81875, rel=1e-12)
    assert t.d2 == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("state", STATES)
def test_paper_model_mass_coriolis_gravity_eq_5_6_10(state) -> None:
    q1, q2, qd1, qd2 = state
    t = terms(q1, q2, qd1, qd2, ArmParams(), "paper")
    m11, m12, m22 = _mass_terms(q2)
    assert (t.m11, t.m12, t.m22) == pytest.approx((m11, m12, m22), rel=1e-12)
    mt2 = M2 + math.pi * RHO * R2**2 * L2
    s2 = math.sin(q2)
    c1 = -L1 * L2 * mt2 * s2 * qd1 * qd2 - L1 * L2 * mt2 * s2 * (qd1 + qd2) * qd2  # Eq. 6
    c2 = L1 * L2 * mt2 * s2 * qd1**2
    assert (t.c1, t.c2) == pytest.approx((c1, c2), rel=1e-12, abs=1e-12)
    nabla1 = RHO * math.pi * R1**2 * L1  # Eq. 10: nabla = rho v
    nabla2 = RHO * math.pi * R2**2 * L2
    c12 = math.cos(q1 + q2)
    h2 = (M2 - nabla2) * L2 * G * c12
    h1 = h2 + (M1 + M2 - nabla1 - nabla2) * L1 * G * math.cos(q1)
    assert (t.h1, t.h2) == pytest.approx((h1, h2), rel=1e-12, abs=1e-12)


def test_table1_masses_rounded_as_printed() -> None:
    """Table 1 prints m_A1 = 2.57, m_A2 = 2.06, m_T1 = 7.57, m_T2 = 4.06 (truncated)."""
    p = ArmParams()
    assert math.floor(p.m_a1 * 100) / 100 == 2.57 and math.floor(p.m_a2 * 100) / 100 == 2.06
    assert math.floor(p.m_t1 * 100) / 100 == 7.57 and math.floor(p.m_t2 * 100) / 100 == 4.06
