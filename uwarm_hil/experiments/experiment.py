"""The paper's experiment, defined once (used by ``paper``, ``pareto``, ``run`` and tests).

Case: Table 1 arm, reference q1d = 0.5 (1 - cos(2 pi t / 10)), q2d = 0.5 sin(2 pi t / 10)
rad, from rest at q = 0, 20 s (two circles in the joint plane), 1 kHz control with
zero-order hold, plant RK4 at 5 kHz, torques quantised as on the bus (0.002 N m).

Two plants:
* ``paper``: the paper's own model structure.  The controller's nominal model has the
  stated error NOMINAL_ERROR (masses -20 %, added mass -30 %, drag -50 %, friction unknown).
* ``cylinder``: the physically consistent arm; the controller keeps the paper model with
  Table 1 values, so the error is structural (tip vs distributed masses, buoyancy arm).

Gains: one set per law, the controller's defaults, which are the output of the procedure
in ``gains`` (bound of the model error on the design case: paper plant, stated error);
used unchanged on both plants.
"""

from __future__ import annotations

from dataclasses import replace

from controller.config import ControllerConfig
from controller.laws import LawName, LawParams
from controller.trajectory import Trajectory
from plant_emulator.physics.arm import PlantConfig
from uwarm_common.arm_model import ArmParams, Model
from uwarm_hil.experiments.gains import scaled_gains, uncertainty_bound

DURATION_S = 20.0
NOMINAL_SMOOTHING = 0.02
NOMINAL_ERROR = {"m1": 0.8, "m2": 0.8, "added_mass_scale": 0.7, "cd1": 0.5, "cd2": 0.5,
                 "kc1": 0.0, "kc2": 0.0, "kv1": 0.0, "kv2": 0.0}
PAPER_REPORTED = {"smc": 10.0, "sm_pidfc_sign": 2.0, "sm_pidfc_exp": 0.8}
PAPER_LAWS: tuple[str, ...] = tuple(PAPER_REPORTED)  # the three laws the paper compares
GAIN_MARGIN = 1.5


def nominal_for(plant: Model) -> ArmParams:
    base = ArmParams(coulomb_smoothing=NOMINAL_SMOOTHING)
    return base.scaled(**NOMINAL_ERROR) if plant == "paper" else base


def design_bound(trajectory: Trajectory = Trajectory()) -> tuple[float, float]:
    return uncertainty_bound(trajectory, ArmParams(), "paper", nominal_for("paper"))


def controller_config(plant: Model, law: LawName, scale: float = 1.0,
                      base: ControllerConfig = ControllerConfig()) -> ControllerConfig:
    return replace(base, law=scaled_gains(base.law, law, scale), nominal=nominal_for(plant))


def plant_config(plant: Model) -> PlantConfig:
    return PlantConfig(model=plant)


def default_law_params(law: LawName) -> LawParams:
    return controller_config("paper", law).law
