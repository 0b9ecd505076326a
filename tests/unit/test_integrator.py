"""RK4 against scipy's DOP853 and energy conservation of the loss-free arm."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant_emulator.physics.dynamics import PlantParams, arm_rhs
from plant_emulator.physics.integrator import RK4
from uwarm_common.arm_model import MODELS, ArmParams, kinetic_energy, potential_energy

X0 = [0.3, -0.6, 0.5, -1.0]


TAU = (3.0, -1.0)  # constant torque, so one DOP853 call over the whole run is the reference


def _rk4_run(params: PlantParams, dt: float, duration: float) -> np.ndarray:
    rk = RK4(arm_rhs, 4)
    x = list(X0)
    for k in range(round(duration / dt)):
        rk.step(k * dt, x, TAU, params, dt)
    return np.array(x)


def _dop853(params: PlantParams, duration: float) -> np.ndarray:
    out = [0.0] * 4

    def f(t, x):
        arm_rhs(t, x, TAU, params, out)
        return list(out)

    sol = solve_ivp(f, (0.0, duration), X0, method="DOP853", rtol=1e-10, atol=1e-12)
    assert sol.success
    return sol.y[:, -1]


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("rate_hz, bound", [(1000, 1e-9), (5000, 1e-10)])
def test_rk4_matches_dop853_over_5s(model, rate_hz, bound) -> None:
    # smooth Coulomb friction: with exact sign() DOP853 stalls at stiction (docs/paper-errata.md E8)
    params = PlantParams(ArmParams(coulomb_smoothing=0.05), model)
    err = np.max(np.abs(_rk4_run(params, 1.0 / rate_hz, 5.0) - _dop853(params, 5.0)))
    print(f"RK4 {rate_hz} Hz vs DOP853, {model}: max |x error| after 5 s = {err:.2e}")
    assert err < bound, f"{model} {rate_hz} Hz: max state error {err:.3e}"


@pytest.mark.parametrize("model", MODELS)
def test_energy_conserved_without_losses(model) -> None:
    arm = ArmParams(cd1=0, cd2=0, kc1=0, kc2=0, kv1=0, kv2=0)
    params = PlantParams(arm, model)
    rk = RK4(arm_rhs, 4)
    x = list(X0)

    def energy() -> float:
        return kinetic_energy(x[1], x[2], x[3], arm, model) + potential_energy(x[0], x[1], arm,
                                                                                model)
    e0 = energy()
    worst = 0.0
    for k in range(25000):  # 5 s at 5 kHz
        rk.step(k * 2e-4, x, (0.0, 0.0), params, 2e-4)
        worst = max(worst, abs(energy() - e0))
    assert worst < 1e-7 * max(1.0, abs(e0)), f"energy drift {worst:.3e} J"
