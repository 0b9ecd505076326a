"""Freshness-bound streams: the CRC covers the sender's epoch, so replays stop counting."""

from __future__ import annotations

import collections

import pytest

from uwarm_common.codec import Receiver, Status, Transmitter, load_codec
from uwarm_common.protocol import bound_receiver, bound_transmitter, epoch_bits

CODEC = load_codec()
ENC = CODEC["ENCODER_FEEDBACK"]
J1 = ENC.index("Encoder_Joint1")


def _recording(start: int, n: int) -> tuple[Transmitter, list[bytes]]:
    tx = bound_transmitter(CODEC, "ENCODER_FEEDBACK", start)
    frames = []
    for k in range(n):
        tx.values[J1] = k % 100_000
        frames.append(bytes(tx.pack()))
    return tx, frames


def _synced(epoch: int) -> Receiver:
    rx = bound_receiver(CODEC, "ENCODER_FEEDBACK")
    rx.synchronise(epoch)
    return rx


def test_epoch_width_comes_from_the_sync_signal() -> None:
    assert epoch_bits(CODEC, "ENCODER_FEEDBACK") == 16
    assert epoch_bits(CODEC, "TORQUE_COMMAND") == 16


def test_nothing_counts_before_a_sync_then_the_stream_crosses_epochs() -> None:
    tx = bound_transmitter(CODEC, "ENCODER_FEEDBACK", 0xFFFF7)  # epoch 0xFFFF, then wraps to 0
    rx = bound_receiver(CODEC, "ENCODER_FEEDBACK")
    first = bytes(tx.pack())
    assert rx.needs_sync and rx.accept(first) == Status.NOT_SYNCED
    rx.synchronise(0xFFFF)  # published before the next frame: epoch of frame 2 onwards
    tx.pack()  # lost
    frames = [bytes(tx.pack()) for _ in range(60)]
    assert [rx.accept(f) for f in frames] == [Status.OK] * 60
    assert rx.lost == 0 and rx.rejected[Status.NOT_SYNCED] == 1 and rx.accepted == 60
    assert rx.values[J1] == 0


def test_a_sync_a_little_old_still_finds_the_epoch() -> None:
    tx, frames = _recording(1000, 100)
    rx = _synced((1000 + 40) >> 4)  # sync published 30 frames before the receiver starts
    assert [rx.accept(f) for f in frames[70:]] == [Status.OK] * 30


def test_replays_from_this_epoch_are_replayed_and_older_fail_the_crc() -> None:
    tx, frames = _recording(5, 200)
    rx = _synced((5 + 100) >> 4)
    assert rx.accept(frames[100]) == Status.OK
    got = collections.Counter()
    for k in range(101, 200):
        assert rx.accept(frames[k]) == Status.OK  # the genuine stream is never disturbed
        for age in range(0, 16):
            got[(age, rx.accept(frames[k - age]))] += 1
    for age in range(16):
        if age == 0:
            assert got[(0, Status.STALE)] == 99
        elif age <= 12:  # behind by 1..12: a valid frame of the window, older than the last
            assert got[(age, Status.REPLAYED)] == 99
        else:  # 13..15 look 3..1 ahead: rebuilt in the next epoch, the CRC fails
            assert got[(age, Status.BAD_CRC)] == 99
    assert rx.accepted == 100


@pytest.mark.parametrize("start", [0, 777, 0xFFF00])
def test_no_replay_between_16_ms_and_1_2_s_old_is_accepted(start) -> None:
    # one replayed frame of every age from 16 to 1215 periods between genuine frames
    tx, frames = _recording(start, 2500)
    rx = _synced(((start + 1300) >> 4) & 0xFFFF)
    accepted_replays = 0
    for k in range(1300, 2500):
        assert rx.accept(frames[k]) == Status.OK
        accepted_replays += rx.accept(frames[k - (k - 1300 + 16)]) == Status.OK
    assert accepted_replays == 0
    assert rx.accepted == 1200


def test_a_rejection_run_asks_for_a_new_sync_and_a_replayed_sync_cannot_move_the_epoch() -> None:
    tx, frames = _recording(300, 100)
    rx = _synced(300 >> 4)
    assert rx.accept(frames[0]) == Status.OK
    rx.synchronise(0x1234)  # a replayed/forged sync while synchronised: ignored
    assert rx.accept(frames[1]) == Status.OK
    garbage = bytes(8)
    for _ in range(rx.resync_after_failures):
        rx.accept(garbage)
    assert rx.needs_sync and rx.accept(frames[2]) == Status.NOT_SYNCED


def test_unbound_receiver_rejects_a_bound_frame() -> None:
    _, frames = _recording(0x12340, 3)  # epoch != 0, so the CRC header differs
    rx = Receiver(ENC)
    assert [rx.accept(f) for f in frames] == [Status.BAD_CRC] * 3


def test_after_a_silence_longer_than_the_counter_window_it_re_anchors_on_time() -> None:
    tx, frames = _recording(64, 60)
    rx = _synced(4)
    ms = 1_000_000
    assert rx.sync_gap_ns == 12 * ms  # (16 - 3 - 1) periods of 1 ms, from the DBC
    assert rx.accept(frames[0], 1 * ms) == Status.OK
    assert rx.accept(frames[1], 2 * ms) == Status.OK
    # 20 frames lost (the counter wrapped): counter arithmetic alone would rebuild it in the
    # wrong epoch; the receiver re-anchors on the 20 ms the sender's clock ran instead
    assert rx.accept(frames[22], 23 * ms) == Status.OK
    assert rx.freshness == 64 + 22
    assert rx.accept(frames[23], 24 * ms) == Status.OK and rx.lost == 0


def test_a_stalled_stream_is_picked_up_again_without_waiting_for_a_sync() -> None:
    """After a silence longer than the counter window (a VM stall), the receiver re-anchors on
    the frames the sender's clock must have sent meanwhile, instead of NOT_SYNCED until the
    next challenge frame."""
    codec = load_codec()
    tx = bound_transmitter(codec, "ENCODER_FEEDBACK", 0x1234 << 4)
    rx = bound_receiver(codec, "ENCODER_FEEDBACK", 3)
    rx.synchronise(0x1234)
    t = 10**9
    for _ in range(5):
        assert rx.accept(bytes(tx.pack()), t) == Status.OK
        t += 1_000_000
    for gap in (17, 40, 100, 250):  # frames the stall swallowed, one per millisecond
        for _ in range(gap - 1):
            tx.pack()
        t += gap * 1_000_000
        assert rx.accept(bytes(tx.pack()), t) == Status.OK, gap
