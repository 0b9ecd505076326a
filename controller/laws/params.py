"""The parameters every law reads (one frozen dataclass; each law uses its own subset)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from controller.fuzzy import FuzzyScaling
from uwarm_common.config import Bounds, ConfigError, Range, check_bounds, require
from uwarm_common.law_ids import LAW_WIRE_IDS


@dataclass(frozen=True)
class LawParams:
    law: str = "sm_pidfc_exp"  # a name in controller.laws.REGISTRY (uwarm_common.law_ids)
    # Defaults: the documented procedure of uwarm_hil.experiments.gains (switching gain = 1.5 x the
    # model-error bound along the reference, N2 = N1 / s_scale), rounded; a test keeps
    # them in step with the procedure.
    lam: tuple[float, float] = (10.0, 10.0)  # lambda (SMC) / lambda1 (SM-PIDFC) [1/s]
    smc_gain: tuple[float, float] = (13.5, 3.5)  # K of the conventional SMC [N m]
    n1: tuple[float, float] = (13.5, 3.5)  # N1: switching gain at kfuzz = 1 [N m]
    n2: tuple[float, float] = (27.0, 7.0)  # N2: linear gain at kfuzz = 1 [N m s/rad]
    alpha: float = 0.02  # exp(-alpha/|s|) boundary [rad/s]
    phi: float = 0.05  # boundary-layer width of smc_boundary's sat(s/phi) [rad/s]
    kfuzz_fixed: float = 0.5  # sm_pidfc_fixed: the constant that replaces the tuner
    fuzzy: FuzzyScaling = field(default_factory=FuzzyScaling)
    tau_max: tuple[float, float] = (50.0, 50.0)  # actuator limits [N m]
    integral_limit: float = 0.5  # |int e| bound [rad s]
    sdot_filter_tau: float = 0.005  # [s]
    eta: float = 0.0  # reaching margin of Eq. 27 [rad/s^2]
    lyapunov_band: float = 0.05  # |s| below which Eq. 27 is not checked [rad/s]

    # every numeric key finite and in range (tuples: each element); ranges far beyond any
    # tuning, tight enough that no product in the law overflows
    BOUNDS: ClassVar[Bounds] = {
        "lam": Range(0.0, 1e4, low_open=True, unit="1/s"),
        "smc_gain": Range(0.0, 1e5, unit="N m"),
        "n1": Range(0.0, 1e5, unit="N m"),
        "n2": Range(0.0, 1e5, unit="N m s/rad"),
        "alpha": Range(0.0, 100.0, unit="rad/s"),
        "phi": Range(0.0, 100.0, low_open=True, unit="rad/s"),
        "kfuzz_fixed": Range(0.0, 1.0),
        "tau_max": Range(0.0, 1e6, low_open=True, unit="N m"),  # the DBC range caps it
        "integral_limit": Range(0.0, 1e3, low_open=True, unit="rad s"),
        "sdot_filter_tau": Range(0.0, 10.0, unit="s"),
        "eta": Range(0.0, 1e6, unit="rad/s^2"),
        "lyapunov_band": Range(0.0, 1e3, unit="rad/s"),
    }

    def __post_init__(self) -> None:
        for name in ("lam", "smc_gain", "n1", "n2", "tau_max"):
            values = getattr(self, name)
            require(all(math.isfinite(v) and v >= 0 for v in values),
                    f"{name} = {list(values)}: expected finite values >= 0")
        require(all(v > 0 for v in self.lam), "lam must be > 0")
        require(all(v > 0 for v in self.tau_max), "tau_max must be > 0")
        require(self.alpha >= 0 and math.isfinite(self.alpha), "alpha must be >= 0")
        require(self.phi > 0 and math.isfinite(self.phi), "phi must be > 0")
        require(0.0 <= self.kfuzz_fixed <= 1.0, "kfuzz_fixed must be in [0, 1]")
        require(self.integral_limit > 0, "integral_limit must be > 0")
        require(self.sdot_filter_tau >= 0, "sdot_filter_tau must be >= 0")
        require(self.eta >= 0 and self.lyapunov_band >= 0, "eta, lyapunov_band must be >= 0")
        check_bounds(self, self.BOUNDS)
        if self.law not in LAW_WIRE_IDS:  # the registry holds the same names (it checks)
            raise ConfigError(f"law = {self.law!r}: expected one of {', '.join(LAW_WIRE_IDS)}")

    @property
    def lam2(self) -> tuple[float, float]:
        return (self.lam[0] ** 2 / 2.0, self.lam[1] ** 2 / 2.0)
