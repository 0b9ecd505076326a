"""One closed-loop case in simulated time and its metrics (shared by the experiment commands).

A case is a plant (structure, current), the controller's nominal model (the experiment's
stated error, or +-x % on every parameter), a reference and the sensing path; ``run_case``
runs one law's parameters on it.  Subcommands import this, never each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from controller.config import ControllerConfig, with_nominal_error
from controller.laws import LawName, LawParams
from controller.trajectory import Trajectory
from plant_emulator.physics.arm import PlantConfig
from plant_emulator.physics.current import CurrentConfig
from uwarm_common.arm_model import ArmParams, Model
from uwarm_hil.experiments import experiment
from uwarm_hil.simulation.closed_loop import Measurement, SimResult, simulate
from uwarm_hil.simulation.metrics import tracking_metrics


def metrics_of(result: SimResult) -> dict[str, Any]:
    tr = result.trace
    m = tracking_metrics(result.col("t"), tr[:, 1:3], tr[:, 5:7], tr[:, 7:9], result.period)
    m["lyapunov_violation_rate"] = (result.lyapunov_violations / result.lyapunov_checked
                                    if result.lyapunov_checked else 0.0)
    m["lyapunov_checked"] = result.lyapunov_checked
    m["lyapunov_violations"] = result.lyapunov_violations
    return m


def run_paper_case(plant: Model, law: LawName, duration: float, measurement: Measurement,
                   scale: float = 1.0) -> tuple[dict[str, Any], SimResult]:
    """The paper experiment's case (stated model error) with the default gains x ``scale``."""
    cfg = experiment.controller_config(plant, law, scale)
    result = simulate(cfg, experiment.plant_config(plant), duration, measurement)
    m = metrics_of(result)
    m["gains"] = {"smc_gain" if law.startswith("smc") else "n1":
                  list(cfg.law.smc_gain if law.startswith("smc") else cfg.law.n1)}
    if not law.startswith("smc"):
        m["gains"]["n2"] = list(cfg.law.n2)
    return m, result


@dataclass(frozen=True)
class Case:
    name: str
    plant: Model = "paper"
    # the controller's nominal error (not the plant's): None, the experiment's stated
    # nominal for this plant; a fraction: with_nominal_error
    nominal_error: float | None = None
    current: float = 0.0  # constant current along +x [m/s]
    trajectory: Trajectory = field(default_factory=Trajectory)

    def nominal(self) -> ArmParams:
        if self.nominal_error is None:
            return experiment.nominal_for(self.plant)
        return with_nominal_error(ArmParams(coulomb_smoothing=experiment.NOMINAL_SMOOTHING),
                                  self.nominal_error)

    def describe(self) -> str:
        e = self.nominal_error
        err = "stated error" if e is None else f"+-{e:.0%} error"
        cur = f", current {self.current:g} m/s" if self.current else ""
        tr = self.trajectory
        ref = "" if tr == Trajectory() else (f", ref A=({tr.amplitude1:g}, {tr.amplitude2:g}) "
                                             f"rad T={tr.period:g} s")
        return f"{self.plant} plant, {err}{cur}{ref}"


def run_case(law: LawParams, case: Case, measurement: Measurement,
             duration: float) -> dict[str, Any]:
    ctrl = replace(ControllerConfig(), law=law, nominal=case.nominal(),
                   trajectory=case.trajectory)
    plant = PlantConfig(model=case.plant, current=CurrentConfig(speed=case.current))
    return metrics_of(simulate(ctrl, plant, duration, measurement))
