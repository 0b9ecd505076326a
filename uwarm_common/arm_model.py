"""The two-link underwater arm of the paper (Eq. 1-14, Table 1) as pure functions.

Shared because it is both the plant emulator's truth and the controller's *nominal* model
(Eq. 23 uses M^, C^, D^, h^, F^); each side builds it with its own parameters, so a model
error is just a different ``ArmParams``.  Plain floats on purpose: for two joints they are
10x faster than numpy small arrays, and the 1 kHz loop and the 5 kHz integrator call this.

Conventions: vertical plane, gravity 9.81 m/s^2 along -y, q1 measured from +x, q2 relative to
link 1.  Everything returned is on the left-hand side of  M q'' + C + D + h + F = tau.

Two model structures share one parameter set:

* ``"paper"``: Eq. 5, 6, 10 as printed (point masses m_Ti = m_i + m_Ai at the link tips,
  weight and buoyancy at the tips), with the typo M22 = 0 corrected to l2^2 m_T2.
* ``"cylinder"``: uniform cylinders (centres of mass and buoyancy at mid-link, rigid inertia
  m l^2/12 about the centre) with transverse added mass by strip theory, m_A/l per metre
  acting on the normal velocity only.

Drag (both): Eq. 8 read physically.  Strip theory, force per metre -rho/2 Cd dia v_n|v_n|
along the link normal, projected on the joints by virtual power, integrated exactly even
where v_n(x) changes sign.  So link 2's drag loads joint 1 too.

Where the paper is wrong or silent (Eq. 1, 3, 5, 8, 10, 12) and what this module does instead:
docs/paper-errata.md E1-E8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import ClassVar, Literal, NamedTuple

from uwarm_common.config import Bounds, Range, check_bounds

Model = Literal["paper", "cylinder"]
MODELS: tuple[Model, ...] = ("paper", "cylinder")


@dataclass(frozen=True)
class ArmParams:
    """Table 1 of the paper.  Added and displaced masses are derived (Eq. 7), not typed in."""

    l1: float = 0.5  # link lengths [m]
    l2: float = 0.4
    r1: float = 0.04  # link radii [m]; the drag diameter is 2 r (Table 1: 0.08 m)
    r2: float = 0.04
    m1: float = 5.0  # dry masses [kg]
    m2: float = 2.0
    rho: float = 1025.0  # sea water [kg/m^3]
    cd1: float = 1.1  # drag coefficients
    cd2: float = 1.1
    kc1: float = 0.2  # Coulomb friction [N m]
    kc2: float = 0.5
    kv1: float = 0.3  # viscous friction [N m s/rad]
    kv2: float = 0.5
    g: float = 9.81
    # Added-mass scale (1 = Eq. 7).  Lets a nominal model carry a stated error.
    added_mass_scale: float = 1.0
    # 0 = exact sign(q') with sign(0) = 0.  > 0 = tanh(q'/eps): for integrator checks and for
    # a controller that must not chatter on encoder noise around zero speed.
    coulomb_smoothing: float = 0.0
    # Buoyancy scale (1 = rho nabla g of Eq. 9): the displaced volume's lift alone, for a
    # campaign that draws it apart from the added mass (the link's flooding, foam).
    buoyancy_scale: float = 1.0

    # finite, and far beyond any arm (a campaign scales Table 1 by up to 20), so that no
    # product in the model overflows
    BOUNDS: ClassVar[Bounds] = {
        **{n: Range(0.0, 100.0, low_open=True, unit="m") for n in ("l1", "l2")},
        **{n: Range(0.0, 10.0, low_open=True, unit="m") for n in ("r1", "r2")},
        **{n: Range(0.0, 1e5, low_open=True, unit="kg") for n in ("m1", "m2")},
        "rho": Range(0.0, 1e5, low_open=True, unit="kg/m^3"),
        "g": Range(0.0, 100.0, low_open=True, unit="m/s^2"),
        **{n: Range(0.0, 1e3) for n in ("cd1", "cd2", "added_mass_scale", "buoyancy_scale")},
        **{n: Range(0.0, 1e4, unit="N m") for n in ("kc1", "kc2")},
        **{n: Range(0.0, 1e4, unit="N m s/rad") for n in ("kv1", "kv2")},
        "coulomb_smoothing": Range(0.0, 100.0, unit="rad/s"),
    }

    def __post_init__(self) -> None:
        for name in ("l1", "l2", "r1", "r2", "m1", "m2", "rho", "g"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"ArmParams.{name} must be finite and > 0, got {value!r}")
        for name in ("cd1", "cd2", "kc1", "kc2", "kv1", "kv2", "added_mass_scale",
                     "coulomb_smoothing", "buoyancy_scale"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"ArmParams.{name} must be finite and >= 0, got {value!r}")
        check_bounds(self, self.BOUNDS)

    @property
    def dia1(self) -> float:
        return 2.0 * self.r1

    @property
    def dia2(self) -> float:
        return 2.0 * self.r2

    @property
    def displaced1(self) -> float:
        """nabla_1 = rho pi r1^2 l1, the mass of water displaced by link 1 [kg]."""
        return self.rho * math.pi * self.r1**2 * self.l1

    @property
    def displaced2(self) -> float:
        return self.rho * math.pi * self.r2**2 * self.l2

    @property
    def m_a1(self) -> float:
        """Eq. 7: m_A1 = pi rho r1^2 l1 (2.576 kg; Table 1 truncates to 2.57)."""
        return self.added_mass_scale * self.displaced1

    @property
    def m_a2(self) -> float:
        return self.added_mass_scale * self.displaced2

    @property
    def m_t1(self) -> float:
        return self.m1 + self.m_a1

    @property
    def m_t2(self) -> float:
        return self.m2 + self.m_a2

    def scaled(self, **factors: float) -> ArmParams:
        """A copy with fields multiplied by factors, e.g. ``scaled(m1=0.8, cd1=0.5)``."""
        values = {name: getattr(self, name) * factor for name, factor in factors.items()}
        return replace(self, **values)

    @cached_property
    def coefficients(self) -> _Coefficients:
        return _Coefficients.of(self)


@dataclass(frozen=True)
class _Coefficients:
    """Products of parameters, computed once so the per-step code only multiplies."""

    l1: float
    l2: float
    l1_4: float  # l1**4, once: a compiled kernel's power need not round as CPython's does
    # paper model
    p_a: float  # l1^2 (mT1 + mT2) + l2^2 mT2
    p_b: float  # l1 l2 mT2
    p_d: float  # l2^2 mT2
    p_g1: float  # (m1 + m2 - nabla1 - nabla2) l1 g
    p_g2: float  # (m2 - nabla2) l2 g
    # cylinder model
    c_a0: float  # (m1 + mA1) l1^2/3 + m2 l1^2
    c_a2: float  # mA2 l1^2           (times cos^2 q2)
    c_b: float  # (m2 + mA2) l1 l2   (times cos q2)
    c_d: float  # (m2 + mA2) l2^2/3
    c_g1a: float  # ((m1 - nabla1)/2 + (m2 - nabla2)) l1 g   (times cos q1)
    c_g2: float  # (m2 - nabla2) l2 g / 2                  (times cos q12)
    # drag and friction
    k_drag1: float  # rho/2 cd1 dia1
    k_drag2: float
    kv1: float
    kv2: float
    kc1: float
    kc2: float
    eps: float = field(default=0.0)

    @classmethod
    def of(cls, p: ArmParams) -> _Coefficients:
        w1 = p.m1 - p.buoyancy_scale * p.displaced1  # weight less buoyancy (x 1.0: exact)
        w2 = p.m2 - p.buoyancy_scale * p.displaced2
        return cls(
            l1=p.l1,
            l2=p.l2,
            l1_4=p.l1**4,
            p_a=p.l1**2 * (p.m_t1 + p.m_t2) + p.l2**2 * p.m_t2,
            p_b=p.l1 * p.l2 * p.m_t2,
            p_d=p.l2**2 * p.m_t2,
            p_g1=(w1 + w2) * p.l1 * p.g,
            p_g2=w2 * p.l2 * p.g,
            c_a0=(p.m1 + p.m_a1) * p.l1**2 / 3.0 + p.m2 * p.l1**2,
            c_a2=p.m_a2 * p.l1**2,
            c_b=(p.m2 + p.m_a2) * p.l1 * p.l2,
            c_d=(p.m2 + p.m_a2) * p.l2**2 / 3.0,
            c_g1a=(0.5 * w1 + w2) * p.l1 * p.g,
            c_g2=0.5 * w2 * p.l2 * p.g,
            k_drag1=0.5 * p.rho * p.cd1 * p.dia1,
            k_drag2=0.5 * p.rho * p.cd2 * p.dia2,
            kv1=p.kv1,
            kv2=p.kv2,
            kc1=p.kc1,
            kc2=p.kc2,
            eps=p.coulomb_smoothing,
        )


class Terms(NamedTuple):
    """Eq. 14 terms at one state, as plain floats (row-major M)."""

    m11: float
    m12: float
    m22: float
    c1: float
    c2: float
    d1: float
    d2: float
    h1: float
    h2: float
    f1: float
    f2: float


def strip_drag_integrals(a: float, b: float, length: float) -> tuple[float, float]:
    """Exact I0 = int_0^L v|v| dx and I1 = int_0^L x v|v| dx for v(x) = a + b x.

    With P, Q the antiderivatives of v^2 and x v^2 (zero at 0): one piece when v keeps its
    sign on [0, L]; where it changes sign at r, sign(a) (2 P(r) - P(L)), likewise for Q.
    """
    if b == 0.0:
        w = a * abs(a)
        return w * length, w * 0.5 * length * length
    aa, ab, bb = a * a, a * b, b * b
    x = length
    x2 = x * x
    p_l = aa * x + ab * x2 + bb * x2 * x / 3.0
    q_l = aa * x2 / 2.0 + 2.0 * ab * x2 * x / 3.0 + bb * x2 * x2 / 4.0
    root = -a / b
    if 0.0 < root < length:
        r2 = root * root
        p_r = aa * root + ab * r2 + bb * r2 * root / 3.0
        q_r = aa * r2 / 2.0 + 2.0 * ab * r2 * root / 3.0 + bb * r2 * r2 / 4.0
        sign = 1.0 if a > 0.0 else -1.0
        return sign * (2.0 * p_r - p_l), sign * (2.0 * q_r - q_l)
    sign = 1.0 if a + b * 0.5 * length >= 0.0 else -1.0
    return sign * p_l, sign * q_l


def _coulomb(kc: float, qd: float, eps: float) -> float:
    if eps > 0.0:
        return kc * math.tanh(qd / eps)
    if qd > 0.0:
        return kc
    if qd < 0.0:
        return -kc
    return 0.0


def terms(
    q1: float, q2: float, qd1: float, qd2: float, params: ArmParams, model: Model = "paper",
    current_x: float = 0.0, current_y: float = 0.0,
) -> Terms:
    """All Eq. 14 terms at (q, q') for the chosen model structure.

    ``current_x, current_y``: a uniform water current [m/s] in the arm's plane; drag then acts
    on the velocity relative to the water (its normal component per link).
    """
    return Terms._make(_terms(q1, q2, qd1, qd2, params, model, current_x, current_y))


def _terms(
    q1: float, q2: float, qd1: float, qd2: float, params: ArmParams, model: Model,
    current_x: float, current_y: float,
) -> tuple[float, ...]:
    """``terms`` as a plain tuple (the integrator's hot path skips the NamedTuple)."""
    cylinder = model == "cylinder"
    if not cylinder and model != "paper":
        raise ValueError(f"unknown arm model {model!r}; expected one of {MODELS}")
    return arm_terms(q1, q2, qd1, qd2, params.coefficients, cylinder, current_x, current_y)


def arm_terms(
    q1: float, q2: float, qd1: float, qd2: float, k: _Coefficients, cylinder: bool,
    current_x: float, current_y: float,
) -> tuple[float, float, float, float, float, float, float, float, float, float, float]:
    """The Eq. 14 terms from the coefficients ``k`` (anything with their fields: the batch
    simulator compiles this function over a record array), as (m11, m12, m22, c1, c2, d1,
    d2, h1, h2, f1, f2).  The one definition of the arm's terms."""
    c2 = math.cos(q2)
    s2 = math.sin(q2)
    c1 = math.cos(q1)
    c12 = math.cos(q1 + q2)
    m11, m12, m22 = mass_matrix(c2, k, cylinder)
    if not cylinder:
        # dM/dq2 = -p_b s2 [[2, 1], [1, 0]]
        dm11 = -2.0 * k.p_b * s2
        dm12 = -k.p_b * s2
        h1 = k.p_g2 * c12 + k.p_g1 * c1
        h2 = k.p_g2 * c12
    else:
        dm11 = -2.0 * k.c_a2 * c2 * s2 - k.c_b * s2
        dm12 = -0.5 * k.c_b * s2
        h1 = k.c_g1a * c1 + k.c_g2 * c12
        h2 = k.c_g2 * c12
    # M depends on q2 only, so C = M' q' q2' - 1/2 [0, q'^T M' q'] (M' = dM/dq2, dM22 = 0).
    c_1 = (dm11 * qd1 + dm12 * qd2) * qd2
    c_2 = dm12 * qd1 * qd2 - 0.5 * (dm11 * qd1 * qd1 + 2.0 * dm12 * qd1 * qd2)
    # Strip-theory drag.  Link 1: v_n = x q1'.  Link 2: v_n = l1 cos(q2) q1' + x (q1' + q2').
    if current_x == 0.0 and current_y == 0.0:
        d1 = k.k_drag1 * qd1 * abs(qd1) * k.l1_4 / 4.0
        i0, i1 = strip_drag_integrals(k.l1 * c2 * qd1, qd1 + qd2, k.l2)
    else:
        # the current's normal component on each link: u . n_i, n_i = (-sin, cos)
        s1 = math.sin(q1)
        s12 = math.sin(q1 + q2)
        un1 = -current_x * s1 + current_y * c1
        un2 = -current_x * s12 + current_y * c12
        d1 = k.k_drag1 * strip_drag_integrals(-un1, qd1, k.l1)[1]
        i0, i1 = strip_drag_integrals(k.l1 * c2 * qd1 - un2, qd1 + qd2, k.l2)
    d1 += k.k_drag2 * (k.l1 * c2 * i0 + i1)
    d2 = k.k_drag2 * i1
    f1 = k.kv1 * qd1 + _coulomb(k.kc1, qd1, k.eps)
    f2 = k.kv2 * qd2 + _coulomb(k.kc2, qd2, k.eps)
    return m11, m12, m22, c_1, c_2, d1, d2, h1, h2, f1, f2


def mass_matrix(c2: float, k: _Coefficients, cylinder: bool) -> tuple[float, float, float]:
    """M(q2) as (m11, m12, m22) from c2 = cos(q2): the one home of M's expressions, for
    ``arm_terms`` and for the controller's bias cancellation (which needs M alone)."""
    if not cylinder:
        return k.p_a + 2.0 * k.p_b * c2, k.p_d + k.p_b * c2, k.p_d
    return k.c_a0 + k.c_a2 * c2 * c2 + k.c_b * c2 + k.c_d, k.c_d + 0.5 * k.c_b * c2, k.c_d


def accelerations(
    q1: float, q2: float, qd1: float, qd2: float, tau1: float, tau2: float,
    params: ArmParams, model: Model = "paper", current_x: float = 0.0, current_y: float = 0.0,
) -> tuple[float, float]:
    """Eq. 18: q'' = M^-1 (tau - C - D - h - F), with the 2x2 inverse written out."""
    cylinder = model == "cylinder"
    if not cylinder and model != "paper":
        raise ValueError(f"unknown arm model {model!r}; expected one of {MODELS}")
    return arm_accelerations(q1, q2, qd1, qd2, tau1, tau2, params.coefficients, cylinder,
                             current_x, current_y)


def arm_accelerations(
    q1: float, q2: float, qd1: float, qd2: float, tau1: float, tau2: float,
    k: _Coefficients, cylinder: bool, current_x: float, current_y: float,
) -> tuple[float, float]:
    """``accelerations`` from the coefficients (``arm_terms``' arguments)."""
    m11, m12, m22, c1, c2, d1, d2, h1, h2, f1, f2 = arm_terms(q1, q2, qd1, qd2, k, cylinder,
                                                             current_x, current_y)
    r1 = tau1 - c1 - d1 - h1 - f1
    r2 = tau2 - c2 - d2 - h2 - f2
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


def kinetic_energy(q2: float, qd1: float, qd2: float, params: ArmParams, model: Model) -> float:
    t = terms(0.0, q2, 0.0, 0.0, params, model)
    return 0.5 * (t.m11 * qd1 * qd1 + 2.0 * t.m12 * qd1 * qd2 + t.m22 * qd2 * qd2)


def potential_energy(q1: float, q2: float, params: ArmParams, model: Model) -> float:
    """Weight minus buoyancy; its gradient is h(q) of Eq. 10 (or the cylinder form)."""
    k = params.coefficients
    s1 = math.sin(q1)
    s12 = math.sin(q1 + q2)
    if model == "paper":
        return k.p_g1 * s1 + k.p_g2 * s12
    return k.c_g1a * s1 + k.c_g2 * s12


def tip_position(q1: float, q2: float, params: ArmParams) -> tuple[float, float]:
    """End-effector (x, y) in the base frame [m]."""
    return (
        params.l1 * math.cos(q1) + params.l2 * math.cos(q1 + q2),
        params.l1 * math.sin(q1) + params.l2 * math.sin(q1 + q2),
    )
