"""What a law step reads of its parameters, as plain numbers: built once from ``LawParams``.

The laws' steps are plain functions (``controller.laws.steps``) that the node calls with
these and that the batch simulator compiles over a record array with the same fields
(``GAIN_FIELDS``), so a field read here is the same read there.
"""

from __future__ import annotations

from controller.laws.params import LawParams

# per joint: a pair; the rest: one number
PAIRS = ("lam", "lam2", "gain", "n1", "n2", "tau_max")
SCALARS = ("alpha", "inv_phi", "kfixed", "bound", "sdot_tau", "eta", "band", "inv_s", "inv_sd")
# the law's form (``LawForm``) as flags the step branches on: exp or sat switch (else sign),
# kfuzz held at kfixed (else the fuzzy tuner's)
FLAGS = ("exp", "sat", "fixed")
GAIN_FIELDS = PAIRS + SCALARS + FLAGS


class Gains:
    __slots__ = GAIN_FIELDS  # slots: the node's attribute reads stay the fast kind

    def __init__(self, p: LawParams, switch: str = "sign", gain: str = "fuzzy") -> None:
        self.lam = p.lam  # lambda (SMC) / lambda1 (SM-PIDFC) [1/s]
        self.lam2 = p.lam2  # lambda2 = lambda1^2 / 2 of a PID surface
        self.gain = p.smc_gain  # K of the SMC laws
        self.n1 = p.n1
        self.n2 = p.n2
        self.tau_max = p.tau_max
        self.alpha = p.alpha
        self.inv_phi = 1.0 / p.phi
        self.kfixed = p.kfuzz_fixed
        self.bound = p.integral_limit
        self.sdot_tau = p.sdot_filter_tau
        self.eta = p.eta
        self.band = p.lyapunov_band
        self.inv_s = 1.0 / p.fuzzy.s_scale
        self.inv_sd = 1.0 / p.fuzzy.sdot_scale
        self.exp = switch == "exp"
        self.sat = switch == "sat"
        self.fixed = gain == "constant"
