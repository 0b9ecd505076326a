"""Reference shapes beyond the paper's: one scalar function for the compiled loop and the
ordinary controller (``ShapedTrajectory``), so both see the same bits.

Every shape starts from rest at q = 0 except where the paper's does not (its q2d starts at
A2 w, docs/paper-errata.md E15):

- ``CIRCLE`` (p = A1, A2, T): the paper's q1d = A1 (1 - cos wt), q2d = A2 sin wt, w = 2 pi / T;
  ``Trajectory.sample``'s formula and operation order.
- ``CHIRP`` (p = A1, A2, f0, f1, D): the same form with phase 2 pi (f0 t + (f1 - f0) t^2 / 2D):
  the frequency sweeps from f0 to f1 over D seconds.
- ``STEPS`` (p = A1, A2, hold, rise): each joint alternates between 0 and its amplitude (joint
  2 between 0 and -A2), a new target every ``hold`` seconds from t = 0.5 s, each move a
  minimum-jerk blend over ``rise`` seconds (C2: the law's q_d'' stays finite).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.trajectory import Trajectory
from uwarm_hil.simulation.batch.compile import _jit

CIRCLE, CHIRP, STEPS = 0, 1, 2
SHAPES = ("circle", "chirp", "steps")
N_PARAMS = 5
STEP_START_S = 0.5


@_jit
def _blend(x: float) -> tuple[float, float, float]:
    """Minimum-jerk s(x) = 10x^3 - 15x^4 + 6x^5 and its first two derivatives, x in [0, 1]."""
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    x2 = x * x
    return (x2 * x * (10.0 + x * (-15.0 + 6.0 * x)), x2 * (30.0 + x * (-60.0 + 30.0 * x)),
            x * (60.0 + x * (-180.0 + 120.0 * x)))


@_jit
def _step_joint(a: float, t: float, hold: float, rise: float) -> tuple[float, float, float]:
    """0 until STEP_START_S, then a, 0, a, ... every ``hold`` s, blended over ``rise``."""
    if t < STEP_START_S:
        return 0.0, 0.0, 0.0
    k = math.floor((t - STEP_START_S) / hold)
    x = (t - STEP_START_S - k * hold) / rise
    s, sd, sdd = _blend(x)
    if k % 2 == 0:  # rising towards a
        return a * s, a * sd / rise, a * sdd / (rise * rise)
    return a * (1.0 - s), -a * sd / rise, -a * sdd / (rise * rise)


@_jit
def shape_reference(shape: int, p: Any, t: float
                    ) -> tuple[float, float, float, float, float, float]:
    """(q1d, q2d, q1d', q2d', q1d'', q2d'') at t for ``shape`` with parameters ``p``."""
    if shape == CIRCLE:
        w = 2.0 * math.pi / p[2]
        c = math.cos(w * t)
        s = math.sin(w * t)
        return (p[0] * (1.0 - c), p[1] * s, p[0] * w * s, p[1] * w * c, p[0] * w * w * c,
                -p[1] * w * w * s)
    if shape == CHIRP:
        kappa = (p[3] - p[2]) / p[4]
        phase = 2.0 * math.pi * (p[2] * t + 0.5 * kappa * t * t)
        w = 2.0 * math.pi * (p[2] + kappa * t)
        wd = 2.0 * math.pi * kappa
        c = math.cos(phase)
        s = math.sin(phase)
        return (p[0] * (1.0 - c), p[1] * s, p[0] * s * w, p[1] * c * w,
                p[0] * (c * w * w + s * wd), p[1] * (c * wd - s * w * w))
    a, ad, add = _step_joint(p[0], t, p[2], p[3])
    b, bd, bdd = _step_joint(-p[1], t, p[2], p[3])
    return a, b, ad, bd, add, bdd


@_jit
def reference_table(shape: int, p: Any, steps: int, period: float) -> Any:
    """(steps, 2) q_d at t_k = k period: the metric's yardstick."""
    out = np.empty((steps, 2))
    for k in range(steps):
        r = shape_reference(shape, p, k * period)
        out[k, 0] = r[0]
        out[k, 1] = r[1]
    return out


@dataclass(frozen=True)
class ShapedTrajectory(Trajectory):
    """A ``Trajectory`` the controller samples through ``reference`` (scalar runs of a draw)."""

    shape: int = CIRCLE
    params: tuple[float, ...] = (0.5, 0.5, 10.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.shape not in range(len(SHAPES)) or len(self.params) != N_PARAMS:
            raise ValueError(f"shape {self.shape} with {len(self.params)} parameters: expected "
                             f"0..{len(SHAPES) - 1} and {N_PARAMS}")

    def coefficients(self) -> None:
        return None  # not the paper's circle alone: sampled through ``sample``

    def sample(self, t: float, out: list[float]) -> None:
        r = shape_reference(self.shape, np.asarray(self.params, dtype=float), t)
        out[0], out[1], out[2], out[3], out[4], out[5] = r
