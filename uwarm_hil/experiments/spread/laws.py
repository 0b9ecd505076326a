"""The laws' free gains as the fair comparison tunes them, and the estimator options.

Every gain a law has is a knob on a log-scaled bound: the switching-gain scale (x the
procedure's per-joint N1 / K, both joints together), lambda, and where the law has them
N2/N1, the fuzzy input scalings, alpha, phi.  ``law_params`` turns knobs into ``LawParams``;
``controller_config`` puts a law on the HIL sensing path with one of the estimators.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from controller.config import ControllerConfig
from controller.fuzzy import FuzzyScaling
from controller.laws import LawParams
from controller.trajectory import Trajectory
from uwarm_common.arm_model import ArmParams
from uwarm_hil.experiments.experiment import default_law_params

LAWS = ("sm_pidfc_exp", "sm_pidfc_fixed", "smc_boundary", "sm_pidfc_sign", "smc")

# name -> (low, high, default); all searched on a log scale
KNOBS: dict[str, tuple[float, float, float]] = {
    # the bounds were widened where a first tuning ended within 2 % of one (exp: N2/N1 at
    # 7.6 of 8; sign and SMC: gain at 0.1 and lambda at 40)
    "gain": (0.01, 10.0, 1.0),  # x the procedure's switching gain (N1 = K), both joints
    "lam": (3.0, 80.0, 10.0),
    "n2_over_n1": (0.25, 32.0, 2.0),  # [s/rad]; the procedure's 1 / s_scale
    "s_scale": (0.01, 2.0, 0.5),
    "sdot_scale": (0.5, 200.0, 5.0),
    "alpha": (0.002, 0.5, 0.02),
    "phi": (0.005, 2.0, 0.05),
}
LAW_KNOBS = {
    "smc": ("gain", "lam"),
    "smc_boundary": ("gain", "lam", "phi"),
    "sm_pidfc_sign": ("gain", "lam", "n2_over_n1", "s_scale", "sdot_scale"),
    "sm_pidfc_exp": ("gain", "lam", "n2_over_n1", "s_scale", "sdot_scale", "alpha"),
    "sm_pidfc_fixed": ("gain", "lam", "n2_over_n1", "alpha"),  # kfuzz 0.5: folded in gain
}

ESTIMATORS: dict[str, dict[str, Any]] = {
    "model + bias (tuned with)": {"velocity_estimator": "model", "velocity_bandwidth_hz": 8.0,
                                  "velocity_start_bandwidth_hz": 30.0,
                                  "velocity_start_s": 0.2, "compensate_bias": True},
    "model, no bias": {"velocity_estimator": "model", "velocity_bandwidth_hz": 8.0,
                       "velocity_start_bandwidth_hz": 30.0, "velocity_start_s": 0.2,
                       "compensate_bias": False},
    "alpha-beta 40 Hz": {"velocity_estimator": "alpha_beta", "velocity_bandwidth_hz": 40.0,
                         "compensate_bias": False},
}
TUNED_WITH = "model + bias (tuned with)"


def knob_value(name: str, u: float) -> float:
    low, high, _ = KNOBS[name]
    return float(math.exp(math.log(low) + min(max(u, 0.0), 1.0) * math.log(high / low)))


def knob_position(name: str, value: float) -> float:
    low, high, _ = KNOBS[name]
    return math.log(value / low) / math.log(high / low)


def law_params(law: str, knobs: dict[str, float]) -> LawParams:
    """The procedure's gains for ``law``, with ``knobs`` applied."""
    base = default_law_params(law)
    g = knobs["gain"]
    n1 = (base.n1[0] * g, base.n1[1] * g)
    ratio = knobs.get("n2_over_n1", KNOBS["n2_over_n1"][2])
    fuzzy = FuzzyScaling(knobs.get("s_scale", base.fuzzy.s_scale),
                         knobs.get("sdot_scale", base.fuzzy.sdot_scale))
    return replace(base, law=law, lam=(knobs["lam"], knobs["lam"]),
                   smc_gain=(base.smc_gain[0] * g, base.smc_gain[1] * g), n1=n1,
                   n2=(n1[0] * ratio, n1[1] * ratio), fuzzy=fuzzy,
                   alpha=knobs.get("alpha", base.alpha), phi=knobs.get("phi", base.phi))


def controller_config(law: LawParams, nominal: ArmParams, trajectory: Trajectory,
                      estimator: str = TUNED_WITH) -> ControllerConfig:
    return replace(ControllerConfig(), law=law, nominal=nominal, trajectory=trajectory,
                   **ESTIMATORS[estimator])
