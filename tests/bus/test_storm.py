"""Malformed and random frames: no crash, no torque outside limits, every frame accounted."""

from __future__ import annotations

import random
import threading

import can
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.config import ControllerConfig
from controller.hardware import ControllerHardware
from controller.node import ControllerNode
from plant_emulator.node import PlantNode, PlantNodeConfig
from uwarm_common.bus import open_bus
from uwarm_common.codec import load_codec
from uwarm_common.protocol import FaultReason, State
from uwarm_hil.simulation import inprocess

CODEC = load_codec()
IDS = [m.frame_id for m in CODEC.messages.values()]


def _nodes() -> tuple[ControllerNode, PlantNode, can.BusABC]:
    bus = open_bus(interface="virtual", channel="storm-unit")
    cfg = ControllerConfig(realtime=inprocess.NO_RT)
    return (ControllerNode(cfg, bus, CODEC),
            PlantNode(PlantNodeConfig(realtime=inprocess.NO_RT), bus, CODEC), bus)


def _accounted_controller(node: ControllerNode) -> int:
    hw = node.hw
    assert isinstance(hw, ControllerHardware)
    return hw.accepted_total() + hw.rejected_total()


def _accounted_plant(node: PlantNode) -> int:
    return node.io.hw.accepted_total() + node.io.hw.rejected_total()


def _feed(cnode: ControllerNode, pnode: PlantNode, msg: can.Message) -> None:
    cnode.hw.handle(msg)
    cnode.hw.operator.clear()  # operator commands are the supervisor's; only counting here
    if pnode.io.hw.handle(msg) >= 0:
        pnode.io.on_torque(pnode.io.hw.torque, 1)


frames = st.builds(
    lambda fid, data, ext, rtr, err: can.Message(arbitration_id=fid, data=data,
                                                 is_extended_id=ext, is_remote_frame=rtr,
                                                 is_error_frame=err),
    st.one_of(st.sampled_from(IDS), st.integers(0, 0x7FF)), st.binary(max_size=8),
    st.booleans(), st.booleans(), st.booleans())


@given(st.lists(frames, min_size=1, max_size=50))
@settings(max_examples=300, deadline=None)
def test_any_frame_is_counted_and_never_crashes(msgs) -> None:
    """Every frame lands in exactly one count, on every ID: acted on, other-node traffic,
    our own echo, or rejected with a reason."""
    cnode, pnode, bus = _nodes()
    try:
        for msg in msgs:
            c0, p0 = _accounted_controller(cnode), _accounted_plant(pnode)
            _feed(cnode, pnode, msg)
            assert _accounted_controller(cnode) - c0 == 1
            assert _accounted_plant(pnode) - p0 == 1
            assert all(abs(t) <= 60.0 for t in pnode.io.guard.tau)
    finally:
        bus.shutdown()


def test_100k_random_frames_all_accounted() -> None:
    rng = random.Random(11)
    cnode, pnode, bus = _nodes()
    sent = 0
    status_ids = {CODEC[n].frame_id for n in ("CONTROLLER_STATUS", "CONTROLLER_SURFACE",
                                              "CONTROLLER_TRACKING", "CONTROLLER_CHALLENGE",
                                              "PLANT_STATUS", "PLANT_CHALLENGE")}
    on_status_ids = 0
    try:
        for _ in range(100_000):
            fid = rng.choice(IDS) if rng.random() < 0.7 else rng.randrange(0x800)
            data = bytes(rng.randrange(256) for _ in range(rng.choice((0, 3, 7, 8, 8, 8))))
            msg = can.Message(arbitration_id=fid, data=data, is_extended_id=False)
            _feed(cnode, pnode, msg)
            sent += 1
            on_status_ids += fid in status_ids
        # all of them, the status and challenge IDs' too (a quarter of a storm on IDs)
        assert _accounted_controller(cnode) == sent == cnode.hw.handled
        assert _accounted_plant(pnode) == sent == pnode.io.hw.handled
        rejected = cnode.hw.rejected_total()
        print(f"\ncontroller: {sent} frames, {on_status_ids} on status/challenge IDs, "
              f"{rejected} rejected, {cnode.hw.rx_feedback.accepted} encoder frames accepted "
              f"(random CRC hits)")
        assert on_status_ids > 0.2 * sent
        assert rejected > 0.95 * sent
        # nothing was sent by these nodes: no frame on their own IDs is an echo
        assert cnode.hw.own_echo == pnode.io.hw.own_echo == 0
    finally:
        bus.shutdown()


def test_storm_into_a_running_lockstep_pair() -> None:
    """100,000 random frames on the bus while the pair runs: it finishes, torques in range."""
    stop = threading.Event()
    counter = {"sent": 0}
    real_open = inprocess.open_bus
    channels: list[str] = []

    def spy(**kw):  # learn the run's virtual channel to storm it
        channels.append(kw["channel"])
        return real_open(**kw)

    def storm() -> None:
        while not channels:
            if stop.wait(0.001):
                return
        bus = real_open(interface="virtual", channel=channels[0])
        rng = random.Random(5)
        try:
            while not stop.is_set() and counter["sent"] < 100_000:
                fid = rng.choice(IDS) if rng.random() < 0.8 else rng.randrange(0x800)
                data = bytes(rng.randrange(256) for _ in range(8))
                bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
                counter["sent"] += 1
                if counter["sent"] % 50 == 0:
                    stop.wait(0.0005)
        finally:
            bus.shutdown()

    inprocess.open_bus = spy  # type: ignore[assignment]
    t = threading.Thread(target=storm, daemon=True)
    t.start()
    try:
        cnode, pnode = inprocess.run_lockstep_virtual(ControllerConfig(), PlantNodeConfig(), 5.0)
    finally:
        stop.set()
        t.join(5)
        inprocess.open_bus = real_open  # type: ignore[assignment]
    log = pnode.log.table()
    # it finishes, or (a storm frame that passed as a challenge with another epoch: 1 in 256
    # random frames on those IDs has a valid CRC) both nodes stop latched with zero torque
    if inprocess.latched(pnode, cnode):
        assert cnode.sup.fault in (FaultReason.EPOCH_CHANGED, FaultReason.BUS_CONFLICT,
                                   FaultReason.PLANT_FAULT)  # the plant's latch bit
        assert pnode.io.guard.tau == [0.0, 0.0] and not cnode.hw.torque.enable
        print(f"\nstorm: stopped latched ({cnode.sup.fault.name}) after {len(log)} periods")
    else:
        assert len(log) == 5000
    assert not len(log) or np.abs(log[:, 6:8]).max() <= 60.0  # DBC range, whatever came
    # a real storm, whatever this machine's speed (a latched pair ends the run early)
    assert counter["sent"] > (100 if inprocess.latched(pnode, cnode) else 2_000)
    c_rej = cnode.hw.rejected_total()
    p_rej = pnode.io.hw.rejected_total()
    print(f"\nstorm: {counter['sent']} frames; controller rejected {c_rej}, plant {p_rej}; "
          f"final state {cnode.sup.state.name} ({cnode.sup.fault.name})")
    assert c_rej > 0 and p_rej > 0
    assert cnode.sup.state in (State.ACTIVE, State.READY, State.FAULT, State.ESTOP)
