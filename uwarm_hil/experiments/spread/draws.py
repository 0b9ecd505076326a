"""The spread: what a user's arm, water and task may be, drawn independently per draw.

- **Plant**: the structure (cylinder or paper, even odds); each dynamic parameter of Table 1
  x U[0.7, 1.3] -- m1, m2, the added mass, the buoyancy, Cd1, Cd2, the Coulomb kc1, kc2
  and viscous kv1, kv2 frictions -- so each is above or below the controller's value,
  independently; the geometry (l1, l2, r1, r2) x U[0.95, 1.05] and the water's density
  x U[0.98, 1.02].  The controller's nominal model is always Table 1 (its smoothed Coulomb
  term): the spread is the model error.
- **Current**: a constant part U[0, 0.5] m/s from a direction U[0, 360) deg, plus a
  Gauss-Markov part of sigma U[0, 0.1] m/s per axis, tau 5 s, with its own seed.
- **Reference**, one of four shapes with even odds: the paper's (A 0.5 / 0.5 rad, T 10 s);
  a circle (A1 = A2 = A, A U[0.1, 0.8] rad, each joint's sign drawn, T U[4, 20] s); a chirp
  (the circle's form, A U[0.1, 0.5], frequency from U[0.05, 0.1] to U[0.15, 0.3] Hz over the
  run); steps (A1, A2 U[0.1, 0.5] rad with drawn signs, a new target every U[1.5, 3.5] s,
  minimum-jerk moves of U[0.8, 2.0] s).

``draw(n, seed)`` gives the table; row k depends only on (seed, k), so the first n rows of a
larger campaign are the smaller campaign's.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controller.trajectory import Trajectory
from plant_emulator.physics.arm import PlantConfig
from plant_emulator.physics.current import CurrentConfig
from uwarm_common.arm_model import ArmParams
from uwarm_hil.experiments.experiment import NOMINAL_SMOOTHING
from uwarm_hil.experiments.spread.references import CHIRP, CIRCLE, STEPS, ShapedTrajectory

DYNAMIC = ("m1", "m2", "added_mass_scale", "buoyancy_scale", "cd1", "cd2", "kc1", "kc2",
           "kv1", "kv2")
GEOMETRY = ("l1", "l2", "r1", "r2")
REFERENCES = ("paper", "circle", "chirp", "steps")
SPREAD = 0.3
GEOMETRY_SPREAD = 0.05
RHO_SPREAD = 0.02


def _row(seed: int, k: int, duration: float) -> dict[str, Any]:
    rng = np.random.default_rng([seed, k])
    u = rng.uniform
    row: dict[str, Any] = {"draw": k, "plant": ("cylinder", "paper")[int(rng.integers(2))]}
    for name in DYNAMIC:
        row[name] = float(u(1.0 - SPREAD, 1.0 + SPREAD))
    for name in GEOMETRY:
        row[name] = float(u(1.0 - GEOMETRY_SPREAD, 1.0 + GEOMETRY_SPREAD))
    row["rho"] = float(u(1.0 - RHO_SPREAD, 1.0 + RHO_SPREAD))
    row["current"] = float(u(0.0, 0.5))
    row["direction_deg"] = float(u(0.0, 360.0))
    row["gm_sigma"] = float(u(0.0, 0.1))
    row["gm_seed"] = int(rng.integers(1, 2**31))
    ref = REFERENCES[int(rng.integers(4))]
    row["reference"] = ref
    s1, s2 = (float(v) for v in rng.choice((-1.0, 1.0), 2))
    if ref == "paper":
        p = (CIRCLE, 0.5, 0.5, 10.0, 0.0, 0.0)
    elif ref == "circle":
        a = float(u(0.1, 0.8))
        p = (CIRCLE, s1 * a, s2 * a, float(u(4.0, 20.0)), 0.0, 0.0)
    elif ref == "chirp":
        a = float(u(0.1, 0.5))
        p = (CHIRP, s1 * a, s2 * a, float(u(0.05, 0.1)), float(u(0.15, 0.3)), duration)
    else:
        p = (STEPS, s1 * float(u(0.1, 0.5)), s2 * float(u(0.1, 0.5)), float(u(1.5, 3.5)),
             float(u(0.8, 2.0)), 0.0)
    row["shape"] = int(p[0])
    for i, v in enumerate(p[1:]):
        row[f"ref{i}"] = float(v)
    return row


def draw(n: int, seed: int, duration: float) -> list[dict[str, Any]]:
    return [_row(seed, k, duration) for k in range(n)]


def nominal() -> ArmParams:
    return ArmParams(coulomb_smoothing=NOMINAL_SMOOTHING)


def plant_of(row: dict[str, Any]) -> PlantConfig:
    arm = ArmParams().scaled(**{n: row[n] for n in (*DYNAMIC, *GEOMETRY, "rho")})
    current = CurrentConfig(speed=row["current"], direction_deg=row["direction_deg"],
                            gm_sigma=row["gm_sigma"], gm_tau=5.0, seed=row["gm_seed"])
    return PlantConfig(model=row["plant"], arm=arm, current=current)


def trajectory_of(row: dict[str, Any]) -> Trajectory:
    params = tuple(float(row[f"ref{i}"]) for i in range(5))
    if row["shape"] == CIRCLE:  # the controller's own Trajectory: the same bits
        return Trajectory(amplitude1=params[0], amplitude2=params[1], period=params[2])
    return ShapedTrajectory(shape=row["shape"], params=params)
