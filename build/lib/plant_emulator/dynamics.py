"""The plant: Eq. 14 as ``f(t, x, u, params)`` over the state x = (q1, q2, q1', q2').

The physics itself lives in :mod:`uwarm_common.arm_model` (the controller's nominal model
uses the same structure with its own parameters); this module is the plant's view of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from uwarm_common.arm_model import MODELS, ArmParams, Model, accelerations, terms

__all__ = ["MODELS", "ArmParams", "Model", "PlantParams", "Terms", "arm_rhs", "arm_terms",
           "forward_dynamics"]


class Terms(NamedTuple):
    """Eq. 14's terms as arrays: M (2x2), C, D, h, F (length 2)."""

    M: np.ndarray
    C: np.ndarray
    D: np.ndarray
    h: np.ndarray
    F: np.ndarray


def arm_terms(q: Sequence[float], qd: Sequence[float], params: ArmParams,
              model: Model = "paper") -> Terms:
    t = terms(float(q[0]), float(q[1]), float(qd[0]), float(qd[1]), params, model)
    return Terms(
        M=np.array([[t.m11, t.m12], [t.m12, t.m22]]),
        C=np.array([t.c1, t.c2]),
        D=np.array([t.d1, t.d2]),
        h=np.array([t.h1, t.h2]),
        F=np.array([t.f1, t.f2]),
    )


def forward_dynamics(q: Sequence[float], qd: Sequence[float], tau: Sequence[float],
                     params: ArmParams, model: Model = "paper") -> np.ndarray:
    """q'' of Eq. 18 as an array."""
    a1, a2 = accelerations(float(q[0]), float(q[1]), float(qd[0]), float(qd[1]),
                           float(tau[0]), float(tau[1]), params, model)
    return np.array([a1, a2])


@dataclass(frozen=True)
class PlantParams:
    """What ``arm_rhs`` needs besides the state and the torque."""

    arm: ArmParams = ArmParams()
    model: Model = "paper"


def arm_rhs(t: float, x: Sequence[float], u: Sequence[float], params: PlantParams,
            out: list[float]) -> None:
    """f(t, x, u, params): writes x' = (q1', q2', q1'', q2'') into ``out`` (no allocation).

    u = (tau1, tau2) or (tau1, tau2, current_x, current_y): the water current is an input."""
    cx, cy = (u[2], u[3]) if len(u) > 2 else (0.0, 0.0)
    qdd1, qdd2 = accelerations(x[0], x[1], x[2], x[3], u[0], u[1], params.arm, params.model,
                               cx, cy)
    out[0] = x[2]
    out[1] = x[3]
    out[2] = qdd1
    out[3] = qdd2
