"""Closed loop in simulated time, in one process, no bus: deterministic to the bit.

Per period k: the plant's state at t_k is measured (ideal q, q', or encoder counts with the
controller's velocity estimate), the controller computes tau_k, the torque optionally passes
through the DBC codec (the quantisation the bus would impose), and the plant integrates
[t_k, t_k+1] with tau_k held.  This is exactly the lockstep HIL data path, minus the bus.

Frame loss (``drop_rate`` > 0): each period draws twice from ``random.Random(drop_seed)``,
feedback frame first, then torque frame.  A lost feedback frame: the controller computes
nothing and its last command stands (the next sample's velocity update spans the gap).  A
lost torque frame: the plant keeps applying the last command it received (the plant's
20 ms watchdog is not modelled).  The trace's torque is what the plant applied.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from typing import Literal

import numpy as np

from controller.config import ControllerConfig
from controller.contract import Sample
from controller.core import ControllerCore
from plant_emulator.physics.arm import Plant, PlantConfig
from uwarm_common.codec import Codec, load_codec

Measurement = Literal["ideal", "encoder"]
TRACE_NAMES = ("t", "q1", "q2", "qd1", "qd2", "q1d", "q2d", "tau1", "tau2", "teq1", "teq2",
               "s1", "s2", "sdot1", "sdot2", "kfuzz1", "kfuzz2")


@dataclass
class SimResult:
    trace: np.ndarray  # (steps, len(TRACE_NAMES))
    lyapunov_checked: int
    lyapunov_violations: int
    period: float

    def col(self, name: str) -> np.ndarray:
        return self.trace[:, TRACE_NAMES.index(name)]


def build_core(cfg: ControllerConfig, counts_per_rev: int) -> ControllerCore:
    """The controller's core, active from the plant's first tick (t = k T at tick k)."""
    core = ControllerCore.of(cfg, counts_per_rev)
    core.start(from_plant_start=True)
    return core


def sample(counts: tuple[int, int], periods: int) -> Sample:
    """A lockstep sample of the plant's encoders, ``periods`` ticks after the last one."""
    return Sample(0, counts[0], counts[1], periods, periods, 0, 0.0, False, False, False,
                  False, False)



class TorqueWire:
    """The torque as the plant receives it: through the DBC's TORQUE_COMMAND encoding and back
    (its scaling and range), with the frame and signal lists allocated once."""

    def __init__(self, codec: Codec) -> None:
        self._msg = codec["TORQUE_COMMAND"]
        self._i1 = self._msg.index("TorqueCmd_Joint1")
        self._i2 = self._msg.index("TorqueCmd_Joint2")
        self._values = [0.0] * len(self._msg.signals)
        self._decoded = [0.0] * len(self._msg.signals)
        self._frame = bytearray(self._msg.length)

    def round_trip(self, tau1: float, tau2: float) -> tuple[float, float]:
        self._values[self._i1], self._values[self._i2] = tau1, tau2
        self._msg.encode(self._values, self._frame)
        self._msg.decode(self._frame, self._decoded)
        return self._decoded[self._i1], self._decoded[self._i2]

def simulate(ctrl: ControllerConfig, plant_cfg: PlantConfig, duration: float,
             measurement: Measurement = "ideal", quantize_torque: bool = True,
             codec: Codec | None = None, counts_per_rev: int | None = None,
             drop_rate: float = 0.0, drop_seed: int = 7) -> SimResult:
    """``counts_per_rev``: encoder resolution (default: the DBC's)."""
    if abs(ctrl.rate_hz - plant_cfg.rate_hz) > 1e-9:
        raise ValueError("controller and plant rates must match in simulation")
    codec = codec or load_codec(ctrl.dbc or None)
    cpr = counts_per_rev or codec.encoder_counts_per_rev("ENCODER_FEEDBACK", "Encoder_Joint1")
    core = build_core(ctrl, cpr)
    plant = Plant(plant_cfg, cpr)
    wire = TorqueWire(codec)
    steps = round(duration * ctrl.rate_hz)
    trace = np.zeros((steps, len(TRACE_NAMES)))
    ws = core.ws
    loss = random.Random(drop_seed) if drop_rate > 0.0 else None
    command = applied = (0.0, 0.0)
    since = 1  # periods since the feedback the controller last used
    for k in range(steps):
        t = k * ctrl.period
        x = plant.x
        counts = plant.encoder_counts() if measurement == "encoder" else (0, 0)
        feedback_lost = loss is not None and loss.random() < drop_rate
        torque_lost = loss is not None and loss.random() < drop_rate
        if feedback_lost:
            since += 1
            core.trajectory.sample(t, core.ref)  # for the trace only
        else:
            if measurement == "encoder":
                tau = core.step(sample(counts, since), True)
            else:
                tau = core.step_state(x[0], x[1], x[2], x[3], since)
            since = 1
            tau1, tau2 = tau[0], tau[1]
            if quantize_torque:
                tau1, tau2 = wire.round_trip(tau1, tau2)
            command = (tau1, tau2)
        if not torque_lost:
            applied = command
        trace[k] = (t, x[0], x[1], x[2], x[3], core.ref[0], core.ref[1], applied[0], applied[1],
                    ws.tau_eq[0], ws.tau_eq[1], ws.s[0], ws.s[1], ws.sdot[0], ws.sdot[1],
                    ws.kfuzz[0], ws.kfuzz[1])
        plant.advance(applied[0], applied[1])
    return SimResult(trace, ws.lyapunov_checked, ws.lyapunov_violations, ctrl.period)
