"""The controller node as wiring over the I/O contract (controller.contract), driven by a
scripted I/O: what comes in as Inputs decides the same cycle's Outputs."""

from __future__ import annotations

import sys
from typing import Any

import pytest

from controller.config import ControllerConfig
from controller.contract import Outputs
from controller.node import ControllerNode
from tests.fake_io import CODEC, ScriptedIO
from uwarm_common.bus import open_bus
from uwarm_common.protocol import FaultReason, OpCommand, Refusal, State
from uwarm_common.runner import CycleTimes
from uwarm_hil.simulation import inprocess

P = 1_000_000


class SealedIO(ScriptedIO):
    """The scripted I/O, which refuses an attribute set by code outside its own module:
    the node reaches it by the contract's calls alone."""

    def __setattr__(self, name: str, value: Any) -> None:
        setter = sys._getframe(1).f_globals.get("__name__")  # noqa: SLF001
        if setter not in ("tests.fake_io", __name__):
            raise AssertionError(f"{setter} set the I/O's {name!r}")
        super().__setattr__(name, value)


class Rig:
    def __init__(self, lockstep: bool = False, channel: str = "node-contract") -> None:
        self.io = SealedIO(P, lockstep, 3, 240.0)
        cfg = ControllerConfig(realtime=inprocess.NO_RT, enable_on_start=True,
                               lockstep=lockstep)
        self.bus = open_bus(interface="virtual", channel=channel)
        self.node = ControllerNode(cfg, self.bus, CODEC, clock=lambda: self.now,
                                   hardware=lambda: self.io)
        self.now = 10 * P
        self.counter = 0
        self.times = CycleTimes()

    def cycle(self, feedback: bool = True, counts: tuple[float, float] = (500.0, 0.0),
              **flags: bool) -> Outputs:
        """One real-time cycle, as the runner calls it; returns what the node wrote."""
        if feedback:
            self.io.feed(*counts, self.counter, self.now - 300_000, **flags)
            self.counter = (self.counter + 1) % 16
        node, c = self.node, self.times
        c.wake = c.deadline = self.now
        node.read(self.now)
        c.read_done = self.now + 10_000
        node.update(c.read_done)
        c.update_done = self.now + 20_000
        node.write(c.update_done)
        c.write_done = self.now + 30_000
        node.record(c)
        node.after(c.write_done)
        node.runner.cycles += 1
        self.now += P
        return self.io.written[-1]

    def close(self) -> None:
        self.bus.shutdown()  # type: ignore[attr-defined]


@pytest.fixture
def rig() -> Any:
    r = Rig()
    yield r
    r.close()


def test_feedback_in_gives_torque_out_in_the_same_cycle(rig: Rig) -> None:
    out = rig.cycle()
    assert rig.node.sup.state == State.ACTIVE  # auto-enabled on the first healthy sample
    assert out.enable and not out.stop and out.tau1 != 0.0
    assert out.status is not None  # the state changed: status at once


def test_an_estop_in_the_inputs_stops_the_same_cycle_and_latches(rig: Rig) -> None:
    rig.cycle()
    rig.io.command(OpCommand.ESTOP)
    out = rig.cycle()
    assert rig.node.sup.state == State.ESTOP
    assert (out.tau1, out.tau2, out.enable, out.stop) == (0.0, 0.0, False, True)
    rig.io.command(OpCommand.ENABLE)
    assert not rig.cycle().enable  # latched: ENABLE alone does nothing


def test_a_verdict_in_the_inputs_faults_before_the_law(rig: Rig) -> None:
    rig.cycle()
    rig.io.verdict(FaultReason.CRC_ERRORS)
    out = rig.cycle()
    assert rig.node.sup.fault == FaultReason.CRC_ERRORS and not rig.node.stepped
    assert (out.tau1, out.enable, out.stop) == (0.0, False, True)


def test_a_command_the_io_refused_is_counted_and_published(rig: Rig) -> None:
    rig.cycle()
    rig.io.command(OpCommand.ENABLE, refusal=int(Refusal.BAD_MAC))
    out = rig.cycle()
    assert rig.node.sup.refusals[Refusal.BAD_MAC] == 1 and out.refusal == Refusal.BAD_MAC


def test_silence_beyond_the_limit_faults_and_the_next_sample_restarts(rig: Rig) -> None:
    rig.cycle()
    for _ in range(rig.node.cfg.feedback_timeout_periods + 1):  # cycles we ran, no sample
        out = rig.cycle(feedback=False)
    assert rig.node.sup.fault == FaultReason.FEEDBACK_STALE and not out.enable
    rig.cycle()
    assert rig.node.last_sample is not None and rig.node.last_sample.restarted


def test_the_plant_fault_bit_of_a_sample_faults(rig: Rig) -> None:
    rig.cycle()
    out = rig.cycle(fault=True)
    assert rig.node.sup.fault == FaultReason.PLANT_FAULT and not out.enable


def test_shutdown_sends_zero_torque_enable_off_and_closes(rig: Rig) -> None:
    rig.cycle()
    rig.node.shutdown_output()
    assert rig.io.written[-1] == Outputs(0.0, 0.0, False, False, None, 0)
    assert rig.io.closed and rig.io.published >= 1


def test_lockstep_polls_the_io_for_the_due_cycle() -> None:
    r = Rig(lockstep=True, channel="node-contract-lockstep")
    try:
        r.node.begin()
        assert not r.node.poll(0.0)  # nothing came: no cycle
        r.io.command(OpCommand.STOP_TRAJECTORY)
        assert not r.node.poll(0.0) and not r.node.sup.trajectory_running  # at once
        r.io.feed(500.0, 0.0, 0, r.now)
        assert r.node.poll(0.0) and r.node.inputs.sample is not None
    finally:
        r.close()


@pytest.mark.parametrize("profile", ["dbc", "cia402"])
@pytest.mark.parametrize("lockstep", [False, True])
def test_each_profiles_io_judges_samples_as_the_run_says(profile: str, lockstep: bool) -> None:
    """The node built by the CLI hands its I/O the run's sampling (lockstep: the counter
    alone, no latency), whatever the profile: no I/O falls back to a default of its own."""
    import can

    from controller.cli import build_parser, configure, make_node
    from controller.contract import Sampling

    args = build_parser().parse_args(["--profile", profile, "--feedback-timeout", "7"]
                                     + (["--lockstep"] if lockstep else []))
    cfg = configure(args)
    bus = can.Bus(interface="virtual", channel=f"sampling-{profile}-{lockstep}")
    try:
        node = make_node(args, cfg, CODEC, bus)
        sampler = node.hw.sampler  # type: ignore[attr-defined]
        expected = Sampling.of(cfg)
        assert (sampler.lockstep, sampler.stale_after, sampler.period_ns) == \
            (lockstep, 7, expected.period_ns)
        assert sampler.command_latency_s == (0.0 if lockstep else cfg.command_latency_us * 1e-6)
    finally:
        bus.shutdown()
