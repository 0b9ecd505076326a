"""The controller's model-based parts receive only the nominal parameters, by construction.

Not judged by performance (an observer given the plant's true parameters would merely do
better): every call the controller makes into the arm model is recorded during a closed-loop
run with a model error, and each one must carry the controller's nominal ``ArmParams``
object, never the plant's.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

import controller.core
import controller.laws.steps
from controller.config import ControllerConfig, with_model_error
from controller.core import ModelAidedVelocity
from plant_emulator.physics.arm import PlantConfig
from uwarm_common.arm_model import ArmParams, _Coefficients
from uwarm_hil.simulation.closed_loop import build_core, simulate


def _configs() -> tuple[ControllerConfig, PlantConfig]:
    nominal = with_model_error(ArmParams(coulomb_smoothing=0.02), 0.3)
    ctrl = replace(ControllerConfig(), nominal=nominal, velocity_estimator="model",
                   compensate_bias=True)
    return ctrl, PlantConfig(model="paper", arm=ArmParams())


def test_the_core_builds_its_observer_and_law_from_the_nominal_model() -> None:
    ctrl, plant = _configs()
    core = build_core(ctrl, 2**20)
    assert isinstance(core.velocity, ModelAidedVelocity)
    assert core.velocity.nominal is ctrl.nominal
    assert core.law.nominal is ctrl.nominal
    assert core.velocity.nominal != plant.arm  # the case does have a model error


@pytest.mark.parametrize("module, name", [(controller.core, "arm_accelerations"),
                                          (controller.laws.steps, "arm_terms"),
                                          (controller.core, "mass_matrix")])
def test_every_model_call_of_the_controller_carries_the_nominal(monkeypatch, module,
                                                                name) -> None:
    ctrl, plant = _configs()
    real = getattr(module, name)
    seen: list[object] = []

    def recording(*args, **kwargs):  # type: ignore[no-untyped-def]
        # the law's step reads the model's coefficients (arm_terms), the rest the params
        seen.append(next(a for a in args if isinstance(a, (ArmParams, _Coefficients))))
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, recording)
    simulate(ctrl, plant, 0.05, "encoder")
    assert len(seen) >= 40, f"{module.__name__}.{name} was called {len(seen)} times"
    assert all(p is ctrl.nominal or p is ctrl.nominal.coefficients for p in seen)
