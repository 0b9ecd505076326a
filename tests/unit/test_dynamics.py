"""The arm model against Table 1, an independent sympy Lagrangian, energy and power balance."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from uwarm_common.arm_model import (
    MODELS,
    ArmParams,
    Model,
    accelerations,
    kinetic_energy,
    potential_energy,
    strip_drag_integrals,
    terms,
)


class ArrayTerms(NamedTuple):
    M: np.ndarray
    C: np.ndarray
    D: np.ndarray
    h: np.ndarray
    F: np.ndarray


def arm_terms(q, qd, params: ArmParams, model: Model = "paper") -> ArrayTerms:
    """Eq. 14's terms as arrays, for comparisons with sympy and numpy."""
    t = terms(float(q[0]), float(q[1]), float(qd[0]), float(qd[1]), params, model)
    return ArrayTerms(np.array([[t.m11, t.m12], [t.m12, t.m22]]), np.array([t.c1, t.c2]),
                      np.array([t.d1, t.d2]), np.array([t.h1, t.h2]), np.array([t.f1, t.f2]))


def forward_dynamics(q, qd, tau, params: ArmParams, model: Model = "paper") -> np.ndarray:
    return np.array(accelerations(float(q[0]), float(q[1]), float(qd[0]), float(qd[1]),
                                  float(tau[0]), float(tau[1]), params, model))

angle = st.floats(-math.pi, math.pi)
speed = st.floats(-4.0, 4.0)


def test_table1_numbers_come_out_of_eq7() -> None:
    p = ArmParams()
    assert p.m_a1 == pytest.approx(2.576, abs=5e-4)
    assert p.m_a2 == pytest.approx(2.061, abs=5e-4)
    assert p.m_t1 == pytest.approx(7.57, abs=0.01)
    assert p.m_t2 == pytest.approx(4.06, abs=0.01)
    assert p.m2 - p.displaced2 == pytest.approx(-0.061, abs=1e-3)  # link 2 slightly buoyant


@pytest.mark.parametrize("model", MODELS)
@given(q1=angle, q2=angle, qd1=speed, qd2=speed)
@settings(max_examples=200, deadline=None)
def test_mass_matrix_symmetric_positive_definite(model, q1, q2, qd1, qd2) -> None:
    M = arm_terms([q1, q2], [qd1, qd2], ArmParams(), model).M
    assert np.allclose(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > 0.0)


def _sympy_lagrangian(model: str, p: ArmParams):
    """M, C, h derived from scratch: kinetic energy of the geometry, Euler-Lagrange."""
    t = sp.symbols("t")
    q1f, q2f = sp.Function("q1")(t), sp.Function("q2")(t)
    x = sp.symbols("x", real=True)
    l1, l2 = sp.Float(p.l1), sp.Float(p.l2)
    g = sp.Float(p.g)
    rho_a1 = sp.Float(p.m_a1) / l1  # transverse added mass per metre
    rho_a2 = sp.Float(p.m_a2) / l2
    e1 = sp.Matrix([sp.cos(q1f), sp.sin(q1f)])
    e2 = sp.Matrix([sp.cos(q1f + q2f), sp.sin(q1f + q2f)])
    n2 = sp.Matrix([-sp.sin(q1f + q2f), sp.cos(q1f + q2f)])
    n1 = sp.Matrix([-sp.sin(q1f), sp.cos(q1f)])
    if model == "paper":  # point masses m_Ti at the tips, all of it moving with the tip
        p1 = l1 * e1
        p2 = p1 + l2 * e2
        v1, v2 = p1.diff(t), p2.diff(t)
        T = sp.Float(p.m_t1) / 2 * v1.dot(v1) + sp.Float(p.m_t2) / 2 * v2.dot(v2)
        V = g * ((p.m1 - p.displaced1) * p1[1] + (p.m2 - p.displaced2) * p2[1])
    else:  # uniform rods: rigid part over all velocity, added mass over the normal velocity
        r1 = x * e1
        r2 = l1 * e1 + x * e2
        v1, v2 = r1.diff(t), r2.diff(t)
        dens1, dens2 = sp.Float(p.m1) / l1, sp.Float(p.m2) / l2
        T = sp.integrate(dens1 / 2 * v1.dot(v1) + rho_a1 / 2 * v1.dot(n1) ** 2, (x, 0, l1))
        T += sp.integrate(dens2 / 2 * v2.dot(v2) + rho_a2 / 2 * v2.dot(n2) ** 2, (x, 0, l2))
        w1, w2 = p.m1 - p.displaced1, p.m2 - p.displaced2
        V = g * (w1 * (l1 / 2 * e1)[1] + w2 * (l1 * e1 + l2 / 2 * e2)[1])
    qs = [q1f, q2f]
    L = T - V
    eqs = [sp.diff(sp.diff(L, qi.diff(t)), t) - sp.diff(L, qi) for qi in qs]
    a = sp.symbols("a1 a2")
    s = sp.symbols("s1 s2 w1 w2")
    subs = {qs[0].diff(t, 2): a[0], qs[1].diff(t, 2): a[1]}
    subs2 = {qs[0].diff(t): s[2], qs[1].diff(t): s[3]}
    subs3 = {qs[0]: s[0], qs[1]: s[1]}
    exprs = [sp.expand(e.subs(subs).subs(subs2).subs(subs3)) for e in eqs]
    return sp.lambdify((*s, *a), exprs, "math")


@pytest.mark.parametrize("model", MODELS)
def test_terms_agree_with_independent_sympy_lagrangian(model) -> None:
    p = ArmParams(cd1=0.0, cd2=0.0, kc1=0.0, kc2=0.0, kv1=0.0, kv2=0.0)
    lhs = _sympy_lagrangian(model, p)
    rng = np.random.default_rng(7)
    for _ in range(40):
        q1, q2, qd1, qd2, a1, a2 = rng.uniform(-3, 3, 6)
        terms = arm_terms([q1, q2], [qd1, qd2], p, model)
        ours = terms.M @ [a1, a2] + terms.C + terms.h
        theirs = lhs(q1, q2, qd1, qd2, a1, a2)
        assert np.allclose(ours, theirs, rtol=1e-9, atol=1e-9), (model, ours, theirs)


@given(a=st.floats(-5, 5), b=st.floats(-10, 10), length=st.floats(0.05, 2.0))
@settings(max_examples=300, deadline=None)
def test_strip_drag_integrals_exact_across_sign_changes(a, b, length) -> None:
    from scipy.integrate import quad

    root = [-a / b] if b != 0 and 0 < -a / b < length else None
    i0, i1 = strip_drag_integrals(a, b, length)
    r0 = quad(lambda x: (a + b * x) * abs(a + b * x), 0, length, points=root)[0]
    r1 = quad(lambda x: x * (a + b * x) * abs(a + b * x), 0, length, points=root)[0]
    scale = 1.0 + abs(a) ** 2 + abs(b) ** 2
    assert i0 == pytest.approx(r0, abs=1e-9 * scale)
    assert i1 == pytest.approx(r1, abs=1e-9 * scale)


@pytest.mark.parametrize("model", MODELS)
@given(q1=angle, q2=angle, qd1=speed, qd2=speed,
       tau1=st.floats(-30, 30), tau2=st.floats(-30, 30))
@settings(max_examples=150, deadline=None)
def test_power_balance_and_drag_dissipates(model, q1, q2, qd1, qd2, tau1, tau2) -> None:
    """dE/dt = q'^T (tau - D - F) along the true motion, and q'^T D >= 0."""
    p = ArmParams()
    terms = arm_terms([q1, q2], [qd1, qd2], p, model)
    qd = np.array([qd1, qd2])
    assert qd @ terms.D >= -1e-12
    qdd = forward_dynamics([q1, q2], qd, [tau1, tau2], p, model)

    def energy(eps: float) -> float:
        qa1, qa2 = q1 + eps * qd1, q2 + eps * qd2
        va1, va2 = qd1 + eps * qdd[0], qd2 + eps * qdd[1]
        return kinetic_energy(qa2, va1, va2, p, model) + potential_energy(qa1, qa2, p, model)

    h = 1e-6
    de_dt = (energy(h) - energy(-h)) / (2 * h)
    expected = qd @ (np.array([tau1, tau2]) - terms.D - terms.F)
    assert de_dt == pytest.approx(expected, rel=1e-5, abs=1e-5)


def test_link2_drag_loads_joint1() -> None:
    p = ArmParams()
    # joint 1 held still, link 2 swinging: joint 1 still feels link 2's drag
    d = arm_terms([0.0, 0.3], [0.0, 2.0], p, "paper").D
    assert d[1] > 0 and d[0] > 0


def test_friction_sign_of_zero_is_zero() -> None:
    f = arm_terms([0.1, 0.2], [0.0, 0.0], ArmParams(), "paper").F
    assert list(f) == [0.0, 0.0]


def test_accelerations_match_array_api() -> None:
    p = ArmParams()
    a = accelerations(0.1, 0.2, 0.3, -0.4, 1.0, 2.0, p, "cylinder")
    b = forward_dynamics([0.1, 0.2], [0.3, -0.4], [1.0, 2.0], p, "cylinder")
    assert a == tuple(b)


@given(q1=angle, q2=angle, qd1=speed, qd2=speed, ux=st.floats(-1, 1), uy=st.floats(-1, 1))
@settings(max_examples=150, deadline=None)
def test_current_drag_is_strip_theory_on_relative_velocity(q1, q2, qd1, qd2, ux, uy) -> None:
    """Drag with a current against a direct quadrature of the relative normal velocity."""
    from scipy.integrate import quad

    from uwarm_common.arm_model import terms

    p = ArmParams()
    t = terms(q1, q2, qd1, qd2, p, "paper", ux, uy)
    k1 = 0.5 * p.rho * p.cd1 * p.dia1
    k2 = 0.5 * p.rho * p.cd2 * p.dia2
    n1 = np.array([-np.sin(q1), np.cos(q1)])
    n2 = np.array([-np.sin(q1 + q2), np.cos(q1 + q2)])
    u = np.array([ux, uy])

    def v1(x):
        return x * qd1 - u @ n1

    def v2(x):
        return p.l1 * np.cos(q2) * qd1 + x * (qd1 + qd2) - u @ n2

    def kinks(a: float, b: float, length: float) -> list[float] | None:
        return [-a / b] if abs(b) > 1e-9 and 0 < -a / b < length else None

    r1 = kinks(-u @ n1, qd1, p.l1)
    r2 = kinks(p.l1 * np.cos(q2) * qd1 - u @ n2, qd1 + qd2, p.l2)
    d1 = quad(lambda x: k1 * v1(x) * abs(v1(x)) * x, 0, p.l1, points=r1)[0]
    d1 += quad(lambda x: k2 * v2(x) * abs(v2(x)) * (p.l1 * np.cos(q2) + x), 0, p.l2,
               points=r2)[0]
    d2 = quad(lambda x: k2 * v2(x) * abs(v2(x)) * x, 0, p.l2, points=r2)[0]
    assert t.d1 == pytest.approx(d1, rel=1e-6, abs=1e-8)
    assert t.d2 == pytest.approx(d2, rel=1e-6, abs=1e-8)
