"""Faults injected on the plant side, through the real nodes (lockstep, virtual bus):
every injected loss is counted by the controller, and tracking degrades gracefully."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from controller.config import ControllerConfig, with_model_error
from controller.node import ControllerNode
from plant_emulator.hardware.faults import BusFaults, FaultConfig
from plant_emulator.node import PlantNodeConfig
from plant_emulator.physics.arm import PlantConfig
from plant_emulator.physics.current import CurrentConfig
from uwarm_common.arm_model import ArmParams
from uwarm_common.bus import open_bus
from uwarm_common.codec import Status, Transmitter, load_codec
from uwarm_common.frames import make_challenge_frame
from uwarm_common.protocol import FaultReason, OpCommand, State, bound_transmitter
from uwarm_hil.simulation import inprocess
from uwarm_hil.simulation.metrics import tracking_metrics

DURATION = 5.0
CODEC = load_codec()


def _percent(pnode) -> float:
    log = pnode.log.table()
    ref = np.array([_ref(t) for t in log[:, 0]])
    return tracking_metrics(log[:, 0], log[:, 2:4], ref, log[:, 6:8], 1e-3)[
        "percent_tracking_error"]


def _ref(t: float) -> tuple[float, float]:
    out = [0.0] * 6
    ControllerConfig().trajectory.sample(t, out)
    return out[0], out[1]


def _never_faulted(cnode: ControllerNode) -> bool:
    events = cnode.sup.events
    return not any("FAULT" in e["event"] for e in events) and any(
        "ACTIVE" in e["event"] for e in events)


def _run(faults: FaultConfig, nominal: ArmParams | None = None, duration: float = DURATION,
         current: CurrentConfig | None = None):
    ctrl = ControllerConfig() if nominal is None else ControllerConfig(nominal=nominal)
    plant = PlantNodeConfig(plant=PlantConfig(current=current or CurrentConfig()), faults=faults)
    return inprocess.run_lockstep_virtual(ctrl, plant, duration)


def test_every_lost_or_damaged_frame_is_counted_by_the_controller() -> None:
    faults = FaultConfig(bus=BusFaults(drop_rate=0.01, corrupt_rate=0.005,
                                       duplicate_rate=0.01, seed=4))
    cnode, pnode = _run(faults)
    inj = pnode.io.hw.injector.counts
    rx = cnode.hw.rx_feedback
    rej = rx.rejected
    print(f"\ninjected {inj}; controller: lost {rx.lost}, "
          f"rejected {[(Status(i).name, n) for i, n in enumerate(rej) if n]}")
    assert inj["tx_dropped"] > 10 and inj["corrupted"] > 5 and inj["duplicated"] > 10
    assert rej[Status.BAD_CRC] == inj["corrupted"]
    assert rej[Status.STALE] == inj["duplicated"]
    # a dropped or corrupted encoder frame is a counter gap at the next good one
    assert rx.lost == inj["tx_dropped"] + inj["corrupted"]
    assert pnode.io.skipped_exchanges == inj["tx_dropped"] + inj["corrupted"] + inj["rx_dropped"]
    assert len(pnode.log.table()) == round(DURATION * 1000)
    assert _never_faulted(cnode)


def test_tracking_under_model_error_current_and_frame_drop() -> None:
    # +-30 %: masses and drag +30 %, added mass and friction -30 %
    nominal = with_model_error(ArmParams(coulomb_smoothing=0.02), 0.3)
    harsh = FaultConfig(bus=BusFaults(drop_rate=0.01, seed=9))
    sea = CurrentConfig(speed=0.2, direction_deg=30.0, gm_sigma=0.05)
    cnode, pnode = _run(harsh, nominal, current=sea)
    worst = _percent(pnode)
    print(f"\ntracking error with +-30 % model error, a 0.2 m/s current and 1 % frame drop: "
          f"{worst:.3f} %")
    assert worst < 2.0  # the same bound as the fault-free tracking tests
    assert _never_faulted(cnode)
    assert pnode.summary()["faults_active"] == ["drop", "current"]


def test_lockstep_with_faults_is_repeatable() -> None:
    faults = FaultConfig(bus=BusFaults(drop_rate=0.02, duplicate_rate=0.02, seed=1))
    sea = CurrentConfig(speed=0.1, gm_sigma=0.05)
    a = _run(faults, duration=1.0, current=sea)[1].log.table()
    b = _run(faults, duration=1.0, current=sea)[1].log.table()
    assert np.array_equal(a[:, :8], b[:, :8])


def _node() -> tuple[ControllerNode, object]:
    codec = CODEC
    bus = open_bus(interface="virtual", channel="estop-unit")
    cfg = ControllerConfig(realtime=inprocess.NO_RT, enable_on_start=True)
    return ControllerNode(cfg, bus, codec), bus


EPOCH = 0x2BAD


def _plant_stream(node: ControllerNode) -> Transmitter:
    """The plant's bound feedback stream, announced to the node by a PLANT_CHALLENGE."""
    import can

    node.hw.handle(can.Message(arbitration_id=CODEC["PLANT_CHALLENGE"].frame_id,
                               data=make_challenge_frame(CODEC, "PLANT_CHALLENGE", 0, EPOCH),
                               is_extended_id=False))
    return bound_transmitter(CODEC, "ENCODER_FEEDBACK", EPOCH << 4)


def _feed_encoder(node: ControllerNode, tx: Transmitter) -> None:
    import can

    node.hw.handle(can.Message(arbitration_id=tx.codec.frame_id, data=bytes(tx.pack()),
                               is_extended_id=False))


def _cycle(node: ControllerNode) -> None:
    """What the runner does with the frames handled so far: read them, then update."""
    now = node.clock()
    node.read(now)
    node.update(now)


def _operator(node: ControllerNode, tx: Transmitter, command: OpCommand) -> None:
    import can

    tx.values[tx.codec.index("OpCmd_Command")] = int(command)
    node.hw.handle(can.Message(arbitration_id=tx.codec.frame_id, data=bytes(tx.pack()),
                               is_extended_id=False))
    _cycle(node)  # the supervisor consumes commands in the next update


def test_estop_zeroes_torque_in_the_same_period_and_latches() -> None:
    node, bus = _node()
    enc = _plant_stream(node)
    op = Transmitter(CODEC["OPERATOR_COMMAND"])
    enc.values[enc.codec.index("Encoder_Joint1")] = 5_000  # off the reference, inside the limit
    try:
        for _ in range(3):
            _feed_encoder(node, enc)
            _cycle(node)
        assert node.sup.state == State.ACTIVE and node.torque1 != 0.0
        _operator(node, op, OpCommand.ESTOP)
        _feed_encoder(node, enc)
        _cycle(node)
        node.write(node.clock())
        assert node.sup.state == State.ESTOP
        assert not node.hw.torque.enable and node.hw.torque.tau1 == 0.0
        _operator(node, op, OpCommand.ENABLE)  # latched: ENABLE alone does nothing
        assert node.sup.state == State.ESTOP
        _operator(node, op, OpCommand.RESET)
        assert node.sup.state == State.READY
        _operator(node, op, OpCommand.ENABLE)
        assert node.sup.state == State.ACTIVE
    finally:
        bus.shutdown()  # type: ignore[attr-defined]


@pytest.fixture
def active() -> Iterator[tuple[ControllerNode, Transmitter]]:
    """A node ACTIVE on its first feedback (enable_on_start), and the plant's stream to it."""
    node, bus = _node()
    enc = _plant_stream(node)
    try:
        _feed_encoder(node, enc)
        _cycle(node)
        assert node.sup.state == State.ACTIVE
        yield node, enc
    finally:
        bus.shutdown()  # type: ignore[attr-defined]


def test_non_finite_law_output_faults_with_zero_torque(active, monkeypatch) -> None:
    node, enc = active
    # e.g. a corrupted reference: the coefficients the core computes it from
    monkeypatch.setattr(node.core, "ref_coefficients", (float("nan"),) * 7)
    _feed_encoder(node, enc)
    _cycle(node)
    assert node.sup.state == State.FAULT and node.sup.fault.name == "NON_FINITE"
    node.write(node.clock())
    assert not node.hw.torque.enable


@pytest.mark.parametrize("kind", ["crc", "jump"])
def test_feedback_errors_fault_the_controller(active, kind) -> None:
    import can

    node, enc = active
    if kind == "crc":
        for _ in range(node.cfg.crc_error_limit):
            bad = bytearray(enc.pack())
            bad[4] ^= 0x01
            node.hw.handle(can.Message(arbitration_id=enc.codec.frame_id, data=bytes(bad),
                                       is_extended_id=False))
        expected = "CRC_ERRORS"
    else:
        for _ in range(6):
            enc.pack()  # six frames never sent: a jump beyond counter_max_delta
        _feed_encoder(node, enc)
        expected = "COUNTER_JUMP"
    _cycle(node)  # the verdict faults the same cycle, before the law
    assert node.torque1 == 0.0
    assert node.sup.state == State.FAULT and node.sup.fault.name == expected


def test_lockstep_plant_silence_is_time_spent_waiting_not_a_stalled_machine() -> None:
    """Lockstep: a frozen machine (one 20 s jump of the clock inside a poll, as a loaded
    host or an emulator stalls both nodes) does not fault; 5 s of real waiting does."""
    from controller.supervisor import LOCKSTEP_FEEDBACK_TIMEOUT_NS

    now = [1_000_000_000]
    bus = open_bus(interface="virtual", channel="lockstep-silence-unit")
    cfg = ControllerConfig(realtime=inprocess.NO_RT, enable_on_start=True, lockstep=True)
    node = ControllerNode(cfg, bus, CODEC, clock=lambda: now[0])
    real_read_one = node.hw.read_one

    def read_one(timeout: float, advance: list[int]) -> bool:
        now[0] += advance.pop(0)  # the clock seen by the node while it waits
        return real_read_one(0.0)

    try:
        enc = _plant_stream(node)
        for _ in range(3):
            _feed_encoder(node, enc)
            _cycle(node)
        assert node.sup.state == State.ACTIVE
        node.begin()
        stall = [20_000_000_000]  # one poll that took 20 s of wall time: a frozen machine
        node.hw.read_one = lambda t: read_one(t, stall)  # type: ignore[method-assign]
        assert not node.poll(0.05) and node.sup.state == State.ACTIVE
        polls = LOCKSTEP_FEEDBACK_TIMEOUT_NS // 50_000_000  # then polls that waited 50 ms
        waits = [50_000_000] * (polls + 1)
        node.hw.read_one = lambda t: read_one(t, waits)  # type: ignore[method-assign]
        for _ in range(polls - 3):
            node.poll(0.05)
        assert node.sup.state == State.ACTIVE  # 20 s + 4.85 s of wall time, 4.85 s waited
        while waits:
            node.poll(0.05)
        assert node.sup.state == State.FAULT and node.sup.fault == FaultReason.FEEDBACK_STALE
    finally:
        bus.shutdown()  # type: ignore[attr-defined]
