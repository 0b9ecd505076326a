"""The plant: Eq. 14 as ``f(t, x, u, params)`` over the state x = (q1, q2, q1', q2').

The physics itself lives in :mod:`uwarm_common.arm_model` (the controller's nominal model
uses the same structure with its own parameters); this module is the plant's view of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

from uwarm_common.arm_model import MODELS, ArmParams, Model, arm_accelerations

if TYPE_CHECKING:
    from uwarm_common.arm_model import _Coefficients


@dataclass(frozen=True)
class PlantParams:
    """What ``arm_rhs`` needs besides the state and the torque."""

    arm: ArmParams = ArmParams()
    model: Model = "paper"

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"unknown arm model {self.model!r}; expected one of {MODELS}")

    # what ``arm_accelerations`` takes, found once (the integrator calls it 20 times a period)
    @cached_property
    def coefficients(self) -> _Coefficients:
        return self.arm.coefficients

    @cached_property
    def cylinder(self) -> bool:
        return self.model == "cylinder"


def arm_rhs(t: float, x: Sequence[float], u: Sequence[float], params: PlantParams,
            out: list[float]) -> None:
    """f(t, x, u, params): writes x' = (q1', q2', q1'', q2'') into ``out`` (no allocation).

    u = (tau1, tau2) or (tau1, tau2, current_x, current_y): the water current is an input."""
    cx, cy = (u[2], u[3]) if len(u) > 2 else (0.0, 0.0)
    qdd1, qdd2 = arm_accelerations(x[0], x[1], x[2], x[3], u[0], u[1], params.coefficients,
                                   params.cylinder, cx, cy)
    out[0] = x[2]
    out[1] = x[3]
    out[2] = qdd1
    out[3] = qdd2
