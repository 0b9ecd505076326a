"""The arm model of ``uwarm_common.arm_model`` over a scenario axis (numpy arrays of shape (N,)).

Every expression keeps the scalar code's operation order, so each element is the same IEEE
result as the scalar model's.  Products with 2.0 or 0.5 may be regrouped (exact scalings).
The only transcendental here is cos/sin: numpy's float64 cos/sin matched CPython's ``math``
bit for bit on 200,000 arguments on the development machine; tanh and exp did not, so the
callers evaluate those through ``math`` (``exact_map``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from uwarm_common.arm_model import ArmParams, Model

Array = np.ndarray


def exact_map(fn: Callable[[float], float], x: Array) -> Array:
    """``fn`` from ``math`` applied element-wise: the scalar code's value, bit for bit."""
    return np.fromiter(map(fn, x.tolist()), dtype=float, count=x.size)


@dataclass(frozen=True)
class Coefficients:
    """``ArmParams.coefficients`` of N arms, one array per field (plus a few exact products)."""

    l1: Array
    l2: Array
    l1_4: Array  # l1**4, as the scalar code computes it
    l1_2: Array  # l1 * l1
    l2_2: Array
    p_a: Array
    p_b: Array
    p_d: Array
    p_g1: Array
    p_g2: Array
    c_a0: Array
    c_a2: Array
    c_b: Array
    c_d: Array
    c_g1a: Array
    c_g2: Array
    k_drag1: Array
    k_drag2: Array
    kv1: Array
    kv2: Array
    kc1: Array
    kc2: Array
    eps: Array
    smooth: bool  # all eps > 0 (tanh Coulomb); False: all eps == 0 (sign)

    @classmethod
    def of(cls, arms: Sequence[ArmParams]) -> Coefficients:
        ks = [a.coefficients for a in arms]

        def col(name: str) -> Array:
            return np.array([getattr(k, name) for k in ks], dtype=float)

        eps = col("eps")
        smooth = bool(np.all(eps > 0.0))
        if not smooth and np.any(eps > 0.0):
            raise ValueError("a batch needs one Coulomb form: coulomb_smoothing all 0 or all > 0")
        fields = {name: col(name) for name in cls.__dataclass_fields__
                  if name not in ("l1_4", "l1_2", "l2_2", "smooth")}
        return cls(l1_4=np.array([k.l1**4 for k in ks]), l1_2=fields["l1"] * fields["l1"],
                   l2_2=fields["l2"] * fields["l2"], smooth=smooth, **fields)


def strip_drag(a: Array, b: Array, length: Array, length2: Array) -> tuple[Array, Array]:
    """``strip_drag_integrals`` element-wise (all three branches, selected per element).

    ``length2`` = length * length.  Divisions by b = 0 happen (and are overridden): call it
    under ``np.errstate(divide="ignore", invalid="ignore")``."""
    aa, ab, bb = a * a, a * b, b * b
    x = length
    x2 = length2
    p_l = aa * x + ab * x2 + bb * x2 * x / 3.0
    q_l = aa * x2 / 2.0 + 2.0 * ab * x2 * x / 3.0 + bb * x2 * x2 / 4.0
    sign_out = np.where(a + b * 0.5 * length >= 0.0, 1.0, -1.0)
    i0 = sign_out * p_l
    i1 = sign_out * q_l
    root = -a / b
    inside = np.flatnonzero((root > 0.0) & (root < length))
    if inside.size:  # v_n changes sign within the link: the two-piece integral there
        ai, ri = a[inside], root[inside]
        aa, ab, bb = aa[inside], ab[inside], bb[inside]
        r2 = ri * ri
        p_r = aa * ri + ab * r2 + bb * r2 * ri / 3.0
        q_r = aa * r2 / 2.0 + 2.0 * ab * r2 * ri / 3.0 + bb * r2 * r2 / 4.0
        sign_in = np.where(ai > 0.0, 1.0, -1.0)
        i0[inside] = sign_in * (2.0 * p_r - p_l[inside])
        i1[inside] = sign_in * (2.0 * q_r - q_l[inside])
    still = np.flatnonzero(b == 0.0)
    if still.size:
        w = a[still] * np.abs(a[still])
        ls = length[still]
        i0[still] = w * ls
        i1[still] = w * 0.5 * ls * ls
    return i0, i1


def _coulomb(kc: Array, qd: Array, eps: Array, smooth: bool) -> Array:
    if smooth:
        return kc * exact_map(math.tanh, qd / eps)
    return kc * np.sign(qd)


@dataclass
class Terms:
    m11: Array
    m12: Array
    m22: Array
    c1: Array
    c2: Array
    d1: Array
    d2: Array
    h1: Array
    h2: Array
    f1: Array
    f2: Array


def terms(q1: Array, q2: Array, qd1: Array, qd2: Array, k: Coefficients, model: Model,
          current: tuple[Array, Array, Array] | None = None) -> Terms:
    """Eq. 14 terms; ``current`` = (cx, cy, flowing) with ``flowing`` = (cx, cy) != 0."""
    c2 = np.cos(q2)
    s2 = np.sin(q2)
    c1 = np.cos(q1)
    q12 = q1 + q2
    c12 = np.cos(q12)
    if model == "paper":
        pb_c2 = k.p_b * c2
        m11 = k.p_a + 2.0 * pb_c2
        m12 = k.p_d + pb_c2
        m22 = k.p_d
        dm12 = -k.p_b * s2
        dm11 = 2.0 * dm12
        h2 = k.p_g2 * c12
        h1 = h2 + k.p_g1 * c1
    else:
        m22 = k.c_d
        cb_c2 = k.c_b * c2
        m12 = k.c_d + 0.5 * cb_c2
        m11 = k.c_a0 + k.c_a2 * c2 * c2 + cb_c2 + k.c_d
        dm11 = -2.0 * k.c_a2 * c2 * s2 - k.c_b * s2
        dm12 = -0.5 * k.c_b * s2
        h2 = k.c_g2 * c12
        h1 = k.c_g1a * c1 + h2
    c_1 = (dm11 * qd1 + dm12 * qd2) * qd2
    cross = dm12 * qd1 * qd2
    c_2 = cross - 0.5 * (dm11 * qd1 * qd1 + 2.0 * cross)
    l1c2 = k.l1 * c2
    w12 = qd1 + qd2
    if current is None:
        d1 = k.k_drag1 * qd1 * np.abs(qd1) * k.l1_4 / 4.0
        i0, i1 = strip_drag(l1c2 * qd1, w12, k.l2, k.l2_2)
    else:
        cx, cy, flowing = current
        un1 = -cx * np.sin(q1) + cy * c1
        un2 = -cx * np.sin(q12) + cy * c12
        d1 = k.k_drag1 * strip_drag(-un1, qd1, k.l1, k.l1_2)[1]
        i0, i1 = strip_drag(l1c2 * qd1 - un2, w12, k.l2, k.l2_2)
        if not flowing.all():  # the scalar code's still-water branch where there is none
            d1_still = k.k_drag1 * qd1 * np.abs(qd1) * k.l1_4 / 4.0
            j0, j1 = strip_drag(l1c2 * qd1, w12, k.l2, k.l2_2)
            d1 = np.where(flowing, d1, d1_still)
            i0 = np.where(flowing, i0, j0)
            i1 = np.where(flowing, i1, j1)
    d1 = d1 + k.k_drag2 * (l1c2 * i0 + i1)
    d2 = k.k_drag2 * i1
    f1 = k.kv1 * qd1 + _coulomb(k.kc1, qd1, k.eps, k.smooth)
    f2 = k.kv2 * qd2 + _coulomb(k.kc2, qd2, k.eps, k.smooth)
    return Terms(m11, m12, m22, c_1, c_2, d1, d2, h1, h2, f1, f2)


def accelerations(q1: Array, q2: Array, qd1: Array, qd2: Array, tau1: Array, tau2: Array,
                  k: Coefficients, model: Model,
                  current: tuple[Array, Array, Array] | None = None) -> tuple[Array, Array]:
    """Eq. 18 (call under ``np.errstate(divide="ignore", invalid="ignore")``)."""
    t = terms(q1, q2, qd1, qd2, k, model, current)
    r1 = tau1 - t.c1 - t.d1 - t.h1 - t.f1
    r2 = tau2 - t.c2 - t.d2 - t.h2 - t.f2
    det = t.m11 * t.m22 - t.m12 * t.m12
    return (t.m22 * r1 - t.m12 * r2) / det, (t.m11 * r2 - t.m12 * r1) / det
