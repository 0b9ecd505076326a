"""SM-PIDFC with the fuzzy tuner switched off: kfuzz held at a constant (the ablation).

Everything else is the paper's exp-switch law (PID surface, k1 exp(-alpha/|s|) sign(s) +
k2 s with k1 = N1 kfuzz, k2 = N2 kfuzz): what remains of its performance without Table 2
is what the tuner did not contribute.
"""

from __future__ import annotations

from controller.laws.params import LawParams
from controller.laws.sm_pidfc import SmPidfc
from uwarm_common.arm_model import ArmParams


class ConstantGain:
    """Stands in for the fuzzy tuner: the same kfuzz whatever s and s'."""

    def __init__(self, value: float) -> None:
        self.value = value

    def __call__(self, s: float, sdot: float) -> float:
        return self.value


class FixedGainSmPidfc(SmPidfc):
    def __init__(self, params: LawParams, nominal: ArmParams) -> None:
        super().__init__(params, nominal, smooth_switch=True)
        self.fuzzy = ConstantGain(params.kfuzz_fixed)
        self.name = "sm_pidfc_fixed"
