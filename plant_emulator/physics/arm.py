"""The emulated arm without I/O: state, RK4 substeps under a zero-order-held torque, encoders.

Time advances only through ``advance``; the node decides whether that follows a wall clock
(real time) or the arrival of torque frames (lockstep).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from plant_emulator.physics.current import Current, CurrentConfig
from plant_emulator.physics.dynamics import PlantParams, arm_rhs
from plant_emulator.physics.encoder import Encoder
from plant_emulator.physics.integrator import RK4
from uwarm_common.arm_model import ArmParams, Model
from uwarm_common.config import Bounds, Range, check_bounds


@dataclass(frozen=True)
class PlantConfig:
    model: Model = "cylinder"
    arm: ArmParams = ArmParams()
    initial_state: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    rate_hz: float = 1000.0  # encoder frames per second (and lockstep period)
    substeps: int = 5  # RK4 steps per period (5 -> 5 kHz)
    encoder_noise_counts: float = 0.0  # Gaussian, standard deviation
    torque_limit: float = 0.0  # drive saturation [N m]; 0 = none beyond the DBC range
    current: CurrentConfig = CurrentConfig()
    seed: int = 1

    BOUNDS: ClassVar[Bounds] = {
        # angles [rad] and speeds [rad/s] alike: far beyond the arm, finite
        "initial_state": Range(-1e3, 1e3),
        "rate_hz": Range(10.0, 10000.0, unit="Hz"),
        "substeps": Range(1, 100),
        "encoder_noise_counts": Range(0.0, 1e6, unit="counts"),
        "torque_limit": Range(0.0, 1e4, unit="N m"),
        "seed": Range(0, 2**63 - 1),
    }

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


def _finite(x: list[float]) -> bool:
    """All four state values finite (unrolled: once or twice per period)."""
    isfinite = math.isfinite
    return isfinite(x[0]) and isfinite(x[1]) and isfinite(x[2]) and isfinite(x[3])


class Plant:
    def __init__(self, config: PlantConfig, counts_per_rev: int) -> None:
        self.config = config
        self.params = PlantParams(config.arm, config.model)
        self.rk4: RK4[PlantParams] = RK4(arm_rhs, 4)
        self.x = list(config.initial_state)
        self.t = 0.0
        self.steps = 0
        self.u = [0.0, 0.0, 0.0, 0.0]  # tau1, tau2, current x, current y
        self.current = Current(config.current)
        self._limit = config.torque_limit
        self.encoder = Encoder(counts_per_rev, config.encoder_noise_counts, config.seed)
        self.counts_per_rad = self.encoder.counts_per_rad

    def _set_input(self, tau1: float, tau2: float) -> None:
        lim = self._limit
        if lim > 0.0:
            tau1 = lim if tau1 > lim else (-lim if tau1 < -lim else tau1)
            tau2 = lim if tau2 > lim else (-lim if tau2 < -lim else tau2)
        self.u[0], self.u[1] = tau1, tau2

    def _step_current(self) -> None:
        if self.config.current.active:
            self.u[2], self.u[3] = self.current.step(self.config.period)

    def advance(self, tau1: float, tau2: float, duration: float | None = None) -> None:
        """Apply (tau1, tau2) with zero-order hold for one period (or ``duration``)."""
        self._set_input(tau1, tau2)
        self._step_current()
        cfg = self.config
        if duration is None:
            # t from the step count, so long runs do not accumulate rounding
            self.rk4.advance(self.t, self.x, self.u, self.params, cfg.period, cfg.substeps)
            self.steps += 1
            self.t = self.steps * cfg.period
        else:
            n = max(1, round(cfg.substeps * duration / cfg.period))
            self.t = self.rk4.advance(self.t, self.x, self.u, self.params, duration, n)
        if not _finite(self.x):
            raise FloatingPointError(f"plant state diverged at t = {self.t:.4f} s: {self.x}")

    def substep(self, tau1: float, tau2: float, dt: float) -> None:
        """One RK4 step of ``dt`` (real-time mode applies torques between substeps)."""
        self._set_input(tau1, tau2)
        self.rk4.step(self.t, self.x, self.u, self.params, dt)
        self.t += dt

    def finish_period(self) -> None:
        """After a period of substeps: re-anchor t to the step count and check the state."""
        self.steps += 1
        self.t = self.steps * self.config.period
        self._step_current()
        if not _finite(self.x):
            raise FloatingPointError(f"plant state diverged at t = {self.t:.4f} s: {self.x}")

    def encoder_counts(self) -> tuple[int, int]:
        """Joint angles quantised to whole counts (``encoder``)."""
        return self.encoder.counts(self.x[0], self.x[1])
