"""SM-PIDFC with the fuzzy tuner switched off: kfuzz held at a constant (the ablation).

Everything else is the paper's exp-switch law (PID surface, k1 exp(-alpha/|s|) sign(s) +
k2 s with k1 = N1 kfuzz, k2 = N2 kfuzz): what remains of its performance without Table 2
is what the tuner did not contribute.  Its step is ``sm_pidfc.pid_step`` with ``Gains.fixed``
(the registry's ``LawForm(gain="constant")``).
"""

from __future__ import annotations

from controller.laws.sm_pidfc import pid_step

__all__ = ["pid_step"]
