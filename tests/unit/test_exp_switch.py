"""alpha of the exp switch, k1 exp(-alpha/|s|) sign(s) + k2 s (Eq. 21), on one hand-made step.

At the first step the integral is 0, so s = e' + lam e.  With q = q' = 0 and the reference
(e1, e2, e1', e2') = (0.01, -0.005, 0.1, -0.02), lam = 10:
    s1 = 0.1 + 10 * 0.01 = 0.2,   s2 = -0.02 + 10 * (-0.005) = -0.07.
The reaching torque tau - tau_eq is checked against these by hand; tau_eq itself is pinned
elsewhere (tests/unit/test_table1_arm.py for the model it uses).
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from controller.core import Workspace
from controller.laws import LawParams, make_law
from uwarm_common.arm_model import ArmParams

REF = [0.01, -0.005, 0.1, -0.02, 0.0, 0.0]  # q1d, q2d, q1d', q2d', q1d'', q2d''
S = (0.2, -0.07)
N1, N2 = (13.5, 3.5), (27.0, 7.0)  # LawParams' defaults


def _step(law: str, **changes: float) -> Workspace:
    params = replace(LawParams(law=law), lam=(10.0, 10.0), n1=N1, n2=N2, **changes)
    ws = Workspace()
    make_law(params, ArmParams()).step(ws, 0.0, 0.0, 0.0, 0.0, list(REF), 1e-3)
    return ws


def _reaching(ws: Workspace) -> list[float]:
    return [ws.tau[i] - ws.tau_eq[i] for i in (0, 1)]


def test_surface_is_the_hand_value() -> None:
    assert _step("sm_pidfc_exp").s == pytest.approx(list(S), abs=1e-15)


def test_exp_switch_with_fixed_kfuzz_by_hand() -> None:
    # kfuzz = 0.5, alpha = 0.08:
    # joint 1: 13.5 * 0.5 * exp(-0.08 / 0.2) + 27 * 0.5 * 0.2
    #        = 6.75 * exp(-0.4) + 2.7 = 6.75 * 0.670320046 + 2.7 = 7.224660311
    # joint 2: 3.5 * 0.5 * (-exp(-0.08 / 0.07)) + 7 * 0.5 * (-0.07)
    #        = -1.75 * 0.318906557 - 0.245 = -0.803086475
    ws = _step("sm_pidfc_fixed", alpha=0.08, kfuzz_fixed=0.5)
    assert _reaching(ws) == pytest.approx([7.224660311, -0.803086475], abs=1e-9)


def test_exp_switch_uses_the_tuners_kfuzz_and_alpha() -> None:
    # the fuzzy law: the same formula with the kfuzz it wrote back (alpha = 0.02 default)
    ws = _step("sm_pidfc_exp")
    k = ws.kfuzz
    expected = [N1[0] * k[0] * math.exp(-0.02 / 0.2) + N2[0] * k[0] * 0.2,
                -N1[1] * k[1] * math.exp(-0.02 / 0.07) + N2[1] * k[1] * -0.07]
    assert _reaching(ws) == pytest.approx(expected, abs=1e-9)
    assert all(1 / 6 <= v <= 5 / 6 for v in k)  # the centroid's range (docs/paper-errata.md E13)


def test_alpha_zero_is_the_sign_switch() -> None:
    # exp(-0 / |s|) = 1: the exp law degenerates to k1 sign(s) + k2 s
    ws = _step("sm_pidfc_fixed", alpha=0.0, kfuzz_fixed=0.5)
    assert _reaching(ws) == pytest.approx([6.75 + 2.7, -1.75 - 0.245], abs=1e-9)


def test_larger_alpha_switches_less() -> None:
    # alpha = 0.2 at s1 = 0.2: exp(-1) = 0.3678794412 -> 6.75 * 0.3678794412 + 2.7 = 5.183186228
    ws = _step("sm_pidfc_fixed", alpha=0.2, kfuzz_fixed=0.5)
    assert _reaching(ws)[0] == pytest.approx(5.183186228, abs=1e-9)
