"""A change of the sender's freshness epoch within a run is a latched fault, not a re-sync
(issue 27 finding 2): on the codec's receiver, and on both nodes' hardware interfaces."""

from __future__ import annotations

import can

from controller.contract import Sampling
from controller.hardware import ControllerHardware
from plant_emulator.hardware.dbc_link import PlantHardware
from plant_emulator.hardware.faults import BusFaults
from uwarm_common.codec import Receiver, Status, load_codec
from uwarm_common.frames import make_challenge_frame, make_operator_frame
from uwarm_common.protocol import FaultReason, OpCommand, bound_receiver, bound_transmitter

CODEC = load_codec()
MS = 1_000_000


def _pair(start: int = 0x1234 << 4) -> tuple[object, Receiver]:
    tx = bound_transmitter(CODEC, "TORQUE_COMMAND", start)
    rx = bound_receiver(CODEC, "TORQUE_COMMAND", 3, latch_epoch_change=True)
    rx.synchronise(tx.epoch)
    return tx, rx


def test_the_genuine_streams_own_challenges_never_latch() -> None:
    """A challenge every 10 frames, across epochs; a silence of 2 s (the sender stalled or
    we did) with the challenge published after it."""
    tx, rx = _pair()
    t = 10**9
    for k in range(3000):
        t += MS
        if k % 10 == 0:
            rx.synchronise(tx.epoch, t)
        assert rx.accept(bytes(tx.pack()), t) == Status.OK
    for _ in range(2000):  # 2 s of frames this receiver never saw
        tx.pack()
    t += 2000 * MS
    rx.synchronise(tx.epoch, t)
    assert not rx.epoch_latched and rx.epoch_changes == 0


def test_a_forged_challenge_latches_and_nothing_counts_until_release() -> None:
    tx, rx = _pair()
    t = 10**9
    for _ in range(20):
        t += MS
        assert rx.accept(bytes(tx.pack()), t) == Status.OK
    rx.synchronise(0x0777, t)  # the forger's epoch
    assert rx.epoch_latched and rx.epoch_changes == 1
    t += MS
    assert rx.accept(bytes(tx.pack()), t) == Status.NOT_SYNCED  # even the genuine stream
    forged = bound_transmitter(CODEC, "TORQUE_COMMAND", 0x0777 << 4)
    assert rx.accept(bytes(forged.pack()), t) == Status.NOT_SYNCED
    assert rx.release_epoch() and not rx.epoch_latched
    rx.synchronise(tx.epoch, t)  # after the RESET: the next sync is taken as the first
    assert rx.accept(bytes(tx.pack()), t + MS) == Status.OK


def test_the_blind_attack_junk_then_forged_challenges_gets_nothing_accepted() -> None:
    """What issue 27 measured: 40 junk frames (the receiver drops its sync after 32 in a row),
    then 3 forged challenges with the forger's epoch, then the forger's stream."""
    tx, rx = _pair()
    t = 10**9
    for _ in range(50):
        t += MS
        rx.accept(bytes(tx.pack()), t)
    for _ in range(40):  # the controller is dead; junk on its ID
        t += MS // 4
        rx.accept(bytes(8), t)
    assert rx.needs_sync  # the old behaviour's opening ...
    forger = bound_transmitter(CODEC, "TORQUE_COMMAND", 0xBEEF << 4)
    for _ in range(3):
        rx.synchronise(forger.epoch, t)  # ... is now an epoch change
    assert rx.epoch_latched and rx.epoch_changes == 3
    got = [rx.accept(bytes(forger.pack()), t + k * MS) for k in range(1, 200)]
    assert set(got) == {Status.NOT_SYNCED}


def test_a_restarted_sender_needs_the_release_then_syncs() -> None:
    tx, rx = _pair()
    t = 10**9
    for _ in range(30):
        t += MS
        rx.accept(bytes(tx.pack()), t)
    again = bound_transmitter(CODEC, "TORQUE_COMMAND", 0x4321 << 4)  # the new process
    t += 3000 * MS
    rx.synchronise(again.epoch, t)
    assert rx.epoch_latched
    assert rx.release_epoch()
    rx.synchronise(again.epoch, t)
    assert rx.accept(bytes(again.pack()), t + MS) == Status.OK


def test_observers_do_not_latch() -> None:
    rx = bound_receiver(CODEC, "TORQUE_COMMAND", None, sync_gap_ns=0)
    tx = bound_transmitter(CODEC, "TORQUE_COMMAND", 0x1000 << 4)
    rx.synchronise(tx.epoch)
    assert rx.accept(bytes(tx.pack())) == Status.OK
    rx.synchronise(0x2222)
    assert not rx.epoch_latched


def _bus(channel: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)


def _msg(name: str, data: bytes) -> can.Message:
    return can.Message(arbitration_id=CODEC[name].frame_id, data=data, is_extended_id=False)


def test_the_plant_latches_zero_torque_on_a_changed_controller_epoch_until_reset() -> None:
    bus = _bus("epoch-plant")
    try:
        hw = PlantHardware(bus, CODEC, 3, BusFaults(), False)
        tx = bound_transmitter(CODEC, "TORQUE_COMMAND", 0x0100 << 4)
        hw.handle(_msg("CONTROLLER_CHALLENGE", make_challenge_frame(
            CODEC, "CONTROLLER_CHALLENGE", 0, tx.epoch)))
        for _ in range(5):
            assert hw.handle(_msg("TORQUE_COMMAND", bytes(tx.pack()))) == 0
        hw.handle(_msg("CONTROLLER_CHALLENGE", make_challenge_frame(
            CODEC, "CONTROLLER_CHALLENGE", 1, 0x7000)))
        assert hw.epoch_changed and hw.conflict and hw.epoch_changes == 1
        assert hw.handle(_msg("TORQUE_COMMAND", bytes(tx.pack()))) < 0  # refused
        hw.clear_latches()  # the operator's RESET
        assert not hw.conflict and not hw.epoch_changed
        hw.handle(_msg("CONTROLLER_CHALLENGE", make_challenge_frame(
            CODEC, "CONTROLLER_CHALLENGE", 2, tx.epoch)))
        assert hw.handle(_msg("TORQUE_COMMAND", bytes(tx.pack()))) == 0
    finally:
        bus.shutdown()


def test_the_controller_faults_epoch_changed_and_a_reset_releases_it() -> None:
    bus = _bus("epoch-ctrl")
    try:
        hw = ControllerHardware(bus, CODEC, 3, 5, sampling=Sampling())
        tx = bound_transmitter(CODEC, "ENCODER_FEEDBACK", 0x0200 << 4)
        hw.handle(_msg("PLANT_CHALLENGE", make_challenge_frame(
            CODEC, "PLANT_CHALLENGE", 0, tx.epoch)))
        for _ in range(5):
            assert hw.handle(_msg("ENCODER_FEEDBACK", bytes(tx.pack()))) == 0
        hw.handle(_msg("PLANT_CHALLENGE", make_challenge_frame(CODEC, "PLANT_CHALLENGE", 1,
                                                               0x0ABC)))
        assert hw.verdict == FaultReason.EPOCH_CHANGED and hw.epoch_latched
        hw.verdict = FaultReason.NONE  # the supervisor took it
        hw.fresh = False
        assert hw.handle(_msg("ENCODER_FEEDBACK", bytes(tx.pack()))) == 1  # nothing counts
        assert not hw.fresh
        hw.handle(_msg("OPERATOR_COMMAND", make_operator_frame(CODEC, 0, OpCommand.RESET)))
        assert not hw.epoch_latched  # unauthenticated node: the RESET releases it
        hw.handle(_msg("PLANT_CHALLENGE", make_challenge_frame(
            CODEC, "PLANT_CHALLENGE", 2, tx.epoch)))
        assert hw.handle(_msg("ENCODER_FEEDBACK", bytes(tx.pack()))) == 0 and hw.fresh
        assert hw.frames_summary()["epoch_changes"] == 1
    finally:
        bus.shutdown()
