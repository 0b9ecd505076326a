"""The real-time node's cache warming: the core's hot path once, on copies, before a deadline.

The estimate's update, the bias cancellation, the reference and the law run once on copies
of their own, from the core's last step, just before a deadline: the cycle then finds their
code and data in the caches.  Nothing the core computes with changes
(tests/unit/test_core_rehearsal.py).
"""

from __future__ import annotations

import copy
import math

from controller.core import AlphaBetaVelocity, ControllerCore, ModelAidedVelocity, Workspace
from controller.laws.steps import reference
from uwarm_common.arm_model import mass_matrix


class Rehearsal:
    """The estimate's update, the bias cancellation, the reference and the law once on
    copies of their own, from the core's last step, just before a deadline: the cycle then
    finds their code and data in the caches.  Nothing the core computes with changes
    (tests/unit/test_core_rehearsal.py)."""

    def __init__(self, core: ControllerCore) -> None:
        self.core = core
        velocity: AlphaBetaVelocity | ModelAidedVelocity = core.velocity
        self.ws = Workspace()
        self.ref = [0.0] * 6
        self.velocity = sv = copy.copy(velocity)
        sv.position, sv.velocity = [0.0, 0.0], [0.0, 0.0]
        if isinstance(sv, ModelAidedVelocity):  # its own state, the scratch law's torque
            sv.bias, sv.older, sv.torque = [0.0, 0.0], [0.0, 0.0], self.ws.tau

    def run(self) -> None:
        core = self.core
        v, sv, q, qd = core.velocity, self.velocity, core.q, core.qd
        sv.position[0], sv.position[1] = v.position[0], v.position[1]
        sv.velocity[0], sv.velocity[1] = v.velocity[0], v.velocity[1]
        sv.started = True
        if isinstance(sv, ModelAidedVelocity) and isinstance(v, ModelAidedVelocity):
            sv.bias[0], sv.bias[1] = v.bias[0], v.bias[1]
            sv.older[0], sv.older[1] = v.older[0], v.older[1]
            sv.samples = v.samples
            sv.update(q[0], q[1], 1, 0.5)
            if core.compensate_bias:
                mass_matrix(math.cos(q[1]), core.law.nominal.coefficients, False)
        else:
            sv.update(q[0], q[1], 1)
        c = core.ref_coefficients
        if c is None:
            core.trajectory.sample(core.ref_time, self.ref)
        else:
            reference(c[0], c[1], c[2], c[3], c[4], c[5], c[6], core.ref_time, self.ref)
        core.law.step(self.ws, q[0], q[1], qd[0], qd[1], core.ref, core.period)
