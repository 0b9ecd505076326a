"""Before ENABLE the real-time arm already moves (the plant runs on the wall clock, zero
torque): the controller node's velocity estimate follows it from the first frame on, so the
law's first step does not take a moving arm for one at rest.  Lockstep, where the plant's
time waits for the controller, starts the estimate on the first ACTIVE sample as before."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import pytest

from controller.config import load_controller_config, with_model_error
from controller.node import ControllerNode
from plant_emulator.physics.arm import Plant, PlantConfig
from tests.fake_io import COUNTER_MODULUS, ScriptedIO
from uwarm_common.bus import open_bus
from uwarm_common.codec import load_codec
from uwarm_common.protocol import OpCommand, State
from uwarm_hil.simulation import inprocess

OPERATING_POINT = Path(__file__).resolve().parents[2] / "configs" / "operating-point.toml"
CODEC = load_codec()
PERIOD_NS = 1_000_000


class FreeArm:
    """The plant with the drives off, one period per frame, its frames handed to the node
    through a scripted I/O (the bus and its checks are tested elsewhere)."""

    def __init__(self, node: ControllerNode, io: ScriptedIO) -> None:
        self.node = node
        self.io = io
        self.plant = Plant(PlantConfig(model="paper"), node.hw.counts_per_rev)
        self.counter = 0
        self.now = 10 * PERIOD_NS
        self.sampled_velocity = 0.0  # joint 2's true velocity at the last frame

    def frame(self) -> None:
        self.io.feed(*self.plant.encoder_counts(), self.counter, self.now)
        self.sampled_velocity = self.plant.x[3]
        self.cycle(self.now + 200_000)
        tau = (self.node.torque1, self.node.torque2)
        self.plant.advance(*tau)
        self.counter = (self.counter + 1) % COUNTER_MODULUS
        self.now += PERIOD_NS

    def cycle(self, now: int) -> None:
        self.node.read(now)
        self.node.update(now)


@contextmanager
def _arm(lockstep: bool, channel: str) -> Iterator[FreeArm]:
    """A node (operating point, +-30 % nominal error, READY) over a scripted free arm; its
    virtual bus shut down afterwards."""
    base = load_controller_config(OPERATING_POINT)
    cfg = replace(base, nominal=with_model_error(base.nominal, 0.3), lockstep=lockstep,
                  enable_on_start=False, realtime=inprocess.NO_RT)
    bus = open_bus(interface="virtual", channel=channel)
    io = ScriptedIO(PERIOD_NS, lockstep, cfg.feedback_timeout_periods, cfg.command_latency_us)
    try:
        yield FreeArm(ControllerNode(cfg, bus, CODEC, hardware=lambda: io), io)
    finally:
        bus.shutdown()


def _enable_after(arm: FreeArm, frames: int) -> None:
    for _ in range(frames):
        arm.frame()
    assert arm.node.sup.state == State.READY
    arm.node.sup.command(OpCommand.ENABLE, 0, True)
    arm.frame()  # the law's first step
    assert arm.node.sup.state == State.ACTIVE and arm.node.stepped


def test_the_law_starts_with_the_velocity_of_the_arm_that_moved_while_ready() -> None:
    with _arm(lockstep=False, channel="startup-rt") as arm:
        node = arm.node
        _enable_after(arm, 40)
        true = arm.sampled_velocity
        assert abs(true) > 0.1  # it did move: 40 ms of free fall
        # the estimate the law used: within 15 % of the velocity at that sample, not zero
        qd = node.core.qd[1]
        print(f"\nestimate {qd:.4f} rad/s, arm {true:.4f} rad/s")
        assert qd == pytest.approx(true, rel=0.15), (qd, true)


def test_a_feedback_gap_while_ready_restarts_the_estimate() -> None:
    with _arm(lockstep=False, channel="startup-gap") as arm:
        node = arm.node
        for _ in range(20):
            arm.frame()
        assert node.core.tracking
        for _ in range(node.cfg.feedback_timeout_periods + 1):  # cycles we ran, no feedback
            arm.now += PERIOD_NS
            arm.cycle(arm.now)
        assert not node.core.tracking  # stale: the estimate stops
        arm.frame()  # the first frame after the gap starts the estimate afresh
        assert node.core.tracking and node.core.velocity.velocity == [0.0, 0.0]


def test_lockstep_starts_the_estimate_on_the_first_active_sample() -> None:
    with _arm(lockstep=True, channel="startup-lockstep") as arm:
        node = arm.node
        _enable_after(arm, 40)
        assert not node.core.tracking
        # as ``uwarm_hil.simulation.closed_loop``: the estimate's first sample
        assert node.core.qd == [0.0, 0.0]
