"""The hardware interfaces, byte for byte, on a scripted bus: frames in, typed values out."""

from __future__ import annotations

import time
from typing import Any

import can
import pytest

from controller.contract import Command, Sampling
from controller.hardware import ControllerHardware
from plant_emulator.hardware.dbc_link import LOST_ON_BUS, PlantHardware
from plant_emulator.hardware.faults import BusFaults
from uwarm_common.codec import Status, load_codec
from uwarm_common.frames import (
    make_challenge_frame,
    make_feedback_frame,
    make_operator_frame,
    make_torque_frame,
)
from uwarm_common.protocol import FaultReason, OpCommand, bound_transmitter
from uwarm_common.streams import JointFeedback

CODEC = load_codec()
TORQUE_ID = CODEC["TORQUE_COMMAND"].frame_id
FEEDBACK_ID = CODEC["ENCODER_FEEDBACK"].frame_id
OPERATOR_ID = CODEC["OPERATOR_COMMAND"].frame_id
PLANT_CHALLENGE_ID = CODEC["PLANT_CHALLENGE"].frame_id
CONTROLLER_CHALLENGE_ID = CODEC["CONTROLLER_CHALLENGE"].frame_id
EPOCH = 0x1234  # the senders' freshness epoch in these tests


def fb(counter: int, c1: int = 0, c2: int = 0, **kw: Any) -> can.Message:
    """An ENCODER_FEEDBACK of the plant's bound stream at EPOCH."""
    return frame(FEEDBACK_ID, make_feedback_frame(CODEC, 0, c1, c2,
                                                  freshness=(EPOCH << 4) | counter, **kw))


def fb_seq(k: int, c1: int = 0) -> can.Message:
    """The k-th feedback frame of the stream from EPOCH on (the epoch advances every 16)."""
    return frame(FEEDBACK_ID, make_feedback_frame(CODEC, 0, c1, 0, freshness=(EPOCH << 4) + k))


def sync(fid: int, message: str) -> can.Message:
    return frame(fid, make_challenge_frame(CODEC, message, 0, EPOCH))


class ScriptedBus:
    """recv() hands out the script (an exception in it is raised, as python-can does for a
    datagram it cannot parse); send() keeps what was sent."""

    def __init__(self, script: list[Any] | None = None) -> None:
        self.script = list(script or [])
        self.sent: list[tuple[int, bytes]] = []

    def recv(self, timeout: float = 0.0) -> can.Message | None:
        if not self.script:
            return None
        item = self.script.pop(0)
        if isinstance(item, Exception):
            raise item
        return item

    def send(self, msg: can.Message) -> None:
        self.sent.append((msg.arbitration_id, bytes(msg.data)))


def frame(fid: int, data: bytes, **kw: Any) -> can.Message:
    return can.Message(arbitration_id=fid, data=data, **({"is_extended_id": False} | kw))


def test_pure_builders_give_the_hand_checked_golden_frames() -> None:
    # the same bytes tests/unit/test_codec.py checks by hand and with a bitwise CRC
    assert make_torque_frame(CODEC, 3, 12.5, -4.25, True, echo_counter=7).hex() == \
        "9c736a18b3f70100"
    assert make_feedback_frame(CODEC, 9, 262144, -131072, watchdog_tripped=True,
                               lockstep=True).hex() == "a0590000040000fe"


def _controller(script: list[Any]) -> tuple[ControllerHardware, ScriptedBus]:
    bus = ScriptedBus(script)
    return ControllerHardware(bus, CODEC, counter_max_delta=3, crc_error_limit=2,  # type: ignore[arg-type]
                              clock=lambda: 1000, sampling=Sampling()), bus


def test_controller_reads_feedback_and_operator_events_as_typed_values() -> None:
    hw, _ = _controller([
        fb(4, 1234, -77),  # before the plant's challenge: its epoch is unknown
        sync(PLANT_CHALLENGE_ID, "PLANT_CHALLENGE"),
        fb(4, 1234, -77, plant_fault=True),
        frame(OPERATOR_ID, make_operator_frame(CODEC, 0, OpCommand.SELECT_LAW, 1)),
    ])
    inputs = hw.read(0)
    assert inputs.rejected == 1 and hw.rx_feedback.rejected[Status.NOT_SYNCED] == 1
    got = inputs.sample
    assert got is not None
    assert (got.counter, got.counts1, got.counts2, got.fault, got.watchdog) == \
        (4, 1234, -77, True, False)
    assert got.arrival_ns == 1000  # no receive timestamp: now
    assert got.periods == 1 and got.restarted  # the stream's first sample
    assert inputs.commands == (Command(OpCommand.SELECT_LAW, 1, 0),)
    again = hw.read(0)  # what was handed over is gone
    assert again.sample is None and again.commands == ()


def test_controller_writes_the_torque_frame_answering_the_last_feedback() -> None:
    hw, bus = _controller([sync(PLANT_CHALLENGE_ID, "PLANT_CHALLENGE"), fb(7)])
    hw.drain(0)
    freshness = (0xBEEF << 4) | 3
    hw.torque_frames.tx = bound_transmitter(CODEC, "TORQUE_COMMAND", freshness)
    hw.write_torque(12.5, -4.25, True)
    sent = make_torque_frame(CODEC, 0, 12.5, -4.25, True, echo_counter=7, freshness=freshness)
    assert bus.sent == [(TORQUE_ID, sent)]
    # the same signals as the hand-checked golden frame; only the CRC binds the epoch
    assert sent[1:] == bytes.fromhex("9c736a18b3f70100")[1:] and sent[0] != 0x9C


def test_our_own_echo_is_known_and_a_frame_we_did_not_send_is_a_bus_conflict() -> None:
    hw, bus = _controller([])
    hw.write_torque(1.0, 2.0, True)
    own = bus.sent[-1][1]
    hw.port.bus.script = [frame(TORQUE_ID, own)]  # type: ignore[attr-defined]
    assert hw.drain(0) == 0 and hw.verdict == FaultReason.NONE
    spoof = make_torque_frame(CODEC, 0, 20.0, 0.0, True, freshness=hw.torque_frames.tx.freshness)
    hw.port.bus.script = [frame(TORQUE_ID, spoof)]  # type: ignore[attr-defined]
    assert hw.drain(0) == 1 and hw.verdict == FaultReason.BUS_CONFLICT and hw.foreign == 1


def test_interleaved_feedback_streams_are_a_bus_conflict() -> None:
    genuine = [fb_seq(k) for k in range(65, 105)]
    spoofed = [fb_seq(k + 1, 99999) for k in range(65, 105)]  # counter = genuine + 1
    # 64 clean frames first: the watch arms only then (start-up backlogs are not talkers)
    script: list[Any] = [sync(PLANT_CHALLENGE_ID, "PLANT_CHALLENGE")]
    script += [fb_seq(k) for k in range(65)]
    for g, f in zip(genuine, spoofed, strict=True):
        script += [f, g]
    hw, _ = _controller(script)
    hw.drain(0)
    assert hw.verdict == FaultReason.BUS_CONFLICT and hw.feedback_watch.tripped


def test_a_backlog_at_start_up_is_not_a_second_talker() -> None:
    """Frames queued before we listened (old epochs, replays of them) come first."""
    old = [fb_seq(k) for k in range(10)] * 3  # the same frames three times: REPLAYED/STALE
    hw, _ = _controller([sync(PLANT_CHALLENGE_ID, "PLANT_CHALLENGE"), *old,
                         *[fb_seq(k) for k in range(10, 80)]])
    hw.drain(0)
    assert hw.verdict == FaultReason.NONE and hw.feedback_watch.tripped == 0


def test_a_stall_backlog_is_judged_by_when_its_frames_came_not_when_we_read_them() -> None:
    """We stalled 60 ms: the socket kept 5 frames, dropped 40 (buffer full), kept the next.
    All are read at one instant; their kernel timestamps show the 40 ms gap, so the
    receiver re-anchors over it instead of calling the next epoch a counter jump."""
    t0 = time.time()
    before = [fb_seq(k) for k in range(5)]
    after = [fb_seq(k) for k in range(45, 60)]
    for k, m in zip([*range(5), *range(45, 60)], [*before, *after], strict=True):
        m.timestamp = t0 + k * 1e-3
    hw, _ = _controller([sync(PLANT_CHALLENGE_ID, "PLANT_CHALLENGE"), *before, *after])
    assert hw.drain(0) == 0 and hw.verdict == FaultReason.NONE
    assert hw.rx_feedback.accepted == 20 and hw.feedback.counter == 59 % 16


def test_what_queued_before_the_first_cycle_is_discarded_and_counted() -> None:
    queued = [fb_seq(k) for k in range(30)] + [frame(0x7FF, b"junk")]
    hw, _ = _controller([sync(PLANT_CHALLENGE_ID, "PLANT_CHALLENGE"), *queued])
    hw.discard_backlog()
    assert hw.port.discarded_before_start == 32  # the challenge, 30 frames, the junk
    assert hw.frames_summary()["discarded_before_start"] == 32
    assert hw.drain(0) == 0 and hw.rx_feedback.accepted == 0  # nothing judged


def test_controller_never_dies_on_a_frame_and_counts_each_rejection() -> None:
    good = bytes(fb(0).data)
    bad_crc = bytes([good[0] ^ 1]) + good[1:]
    hw, _ = _controller([
        sync(PLANT_CHALLENGE_ID, "PLANT_CHALLENGE"),
        can.CanOperationError("DLC 8 does not match data length 5"),  # python-can refused it
        frame(0x7AB, bytes(8)),  # unknown ID
        frame(FEEDBACK_ID, good, is_extended_id=True),  # not a classic 11-bit data frame
        frame(FEEDBACK_ID, good[:5]),  # short
        frame(FEEDBACK_ID, bad_crc), frame(FEEDBACK_ID, bad_crc),
    ])
    total = 0
    while hw.port.bus.script:  # type: ignore[attr-defined]
        total += hw.drain(0)  # a receive error ends one read; the next goes on
    assert total == 6 and hw.rejected_total() == 6
    r = hw.frames_summary()["rejected"]
    assert (r["RECEIVE_ERROR"], r["UNKNOWN_ID"], r["NOT_DATA"], r["BAD_DLC"], r["BAD_CRC"]) == \
        (1, 1, 1, 1, 2)
    assert hw.verdict == FaultReason.CRC_ERRORS  # two in a row = the configured limit
    assert "DLC 8" in hw.port.last_error


def test_controller_counter_jump_is_a_verdict() -> None:
    hw, _ = _controller([sync(PLANT_CHALLENGE_ID, "PLANT_CHALLENGE"), fb(0), fb(9)])
    hw.drain(0)
    assert hw.verdict == FaultReason.COUNTER_JUMP


def _plant(script: list[Any], faults: BusFaults | None = None,
           lockstep: bool = False) -> tuple[PlantHardware, ScriptedBus]:
    bus = ScriptedBus(script)
    return PlantHardware(bus, CODEC, 3, faults or BusFaults(), lockstep,  # type: ignore[arg-type]
                         clock=lambda: 5000), bus


def test_plant_reads_torque_and_operator_frames() -> None:
    torques: list[tuple[float, float, bool, int]] = []
    ops: list[int] = []
    hw, _ = _plant([sync(CONTROLLER_CHALLENGE_ID, "CONTROLLER_CHALLENGE"),
                    frame(TORQUE_ID, make_torque_frame(CODEC, 0, 12.5, -4.25, True, 7,
                                                       freshness=EPOCH << 4)),
                    frame(OPERATOR_ID, make_operator_frame(CODEC, 0, OpCommand.ESTOP)),
                    frame(0x123, b"\x00")])
    rejected = hw.read(0, lambda c, now: torques.append((c.tau1, c.tau2, c.enable,
                                                         c.echo_counter)),
                       lambda e: ops.append(e.command))
    assert torques == [(12.5, -4.25, True, 7)] and ops == [OpCommand.ESTOP]
    assert rejected == 1 and hw.unknown_id == 1


def test_plant_writes_feedback_and_remembers_when() -> None:
    hw, bus = _plant([])
    fbk = JointFeedback()
    fbk.counts1, fbk.counts2, fbk.watchdog_tripped, fbk.lockstep = 262144, -131072, True, True
    hw.feedback_frames.tx = bound_transmitter(CODEC, "ENCODER_FEEDBACK", (EPOCH << 4) | 9)
    assert hw.sender.write(fbk)
    expected = make_feedback_frame(CODEC, 0, 262144, -131072, watchdog_tripped=True,
                                   lockstep=True, freshness=(EPOCH << 4) | 9)
    assert bus.sent == [(FEEDBACK_ID, expected)]
    assert expected[1:] == bytes.fromhex("a0590000040000fe")[1:]  # the golden frame's signals
    assert fbk.counter == 9 and hw.sent_ns[9] == 5000


@pytest.mark.parametrize("seed", range(3))
def test_plant_lockstep_reports_a_torque_frame_lost_on_the_emulated_bus(seed) -> None:
    hw, _ = _plant([frame(TORQUE_ID, make_torque_frame(CODEC, 0, 1.0, 1.0, True, 2,
                                                       freshness=EPOCH << 4))],
                   BusFaults(drop_rate=1.0, seed=seed), lockstep=True)
    assert hw.read_one(0.0) == (LOST_ON_BUS, False)
    assert hw.injector.counts["rx_dropped"] == 1


class KernelFilteredBus(ScriptedBus):
    """A SocketCAN bus as the kernel filters it: after ``set_filters`` only matching data
    frames (and every error frame) reach ``recv``."""

    __module__ = "can.interfaces.socketcan.socketcan"  # what BusPort looks for

    def __init__(self, script: list[Any]) -> None:
        super().__init__(script)
        self.wanted: set[int] | None = None
        self._is_filtered = False

    def set_filters(self, filters: list[dict[str, Any]]) -> None:
        assert all(f["can_mask"] == 0x7FF and not f["extended"] for f in filters)
        self.wanted = {f["can_id"] for f in filters}
        self._is_filtered = True

    def recv(self, timeout: float = 0.0) -> can.Message | None:
        while (msg := super().recv(timeout)) is not None:
            if self.wanted is None or msg.is_error_frame or msg.arbitration_id in self.wanted:
                return msg
        return None


def test_on_socketcan_each_node_asks_the_kernel_for_exactly_what_it_acts_on() -> None:
    """The controller still syncs, reads feedback and sees a second talker on its torque
    ID; the plant still takes torque; frames of other IDs never reach either."""
    status_id = CODEC["CONTROLLER_STATUS"].frame_id
    other = [frame(0x123, b"\x00"), frame(CODEC["PLANT_STATUS"].frame_id, bytes(8))]
    bus = KernelFilteredBus([sync(PLANT_CHALLENGE_ID, "PLANT_CHALLENGE"), *other, fb(1),
                             frame(TORQUE_ID, bytes(8))])
    ctrl = ControllerHardware(bus, CODEC, counter_max_delta=3, crc_error_limit=2,  # type: ignore[arg-type]
                              clock=lambda: 1000, sampling=Sampling())
    assert ctrl.port.kernel_filters == sorted(
        (FEEDBACK_ID, OPERATOR_ID, PLANT_CHALLENGE_ID, TORQUE_ID))
    assert ctrl.drain(0) == 1 and ctrl.fresh and ctrl.foreign == 1 and ctrl.unknown_id == 0
    torques: list[float] = []
    bus = KernelFilteredBus([sync(CONTROLLER_CHALLENGE_ID, "CONTROLLER_CHALLENGE"), *other,
                             frame(TORQUE_ID, make_torque_frame(CODEC, 0, 12.5, -4.25, True, 7,
                                                                freshness=EPOCH << 4))])
    plant = PlantHardware(bus, CODEC, 3, BusFaults(), False,  # type: ignore[arg-type]
                          clock=lambda: 5000)
    assert plant.port.kernel_filters == sorted(
        (TORQUE_ID, OPERATOR_ID, CONTROLLER_CHALLENGE_ID, status_id, FEEDBACK_ID))
    assert plant.read(0, lambda c, now: torques.append(c.tau1), lambda e: None) == 0
    assert torques == [12.5] and plant.unknown_id == 0


def test_elsewhere_no_filters_are_set_and_other_ids_are_still_counted() -> None:
    """python-can would filter after the wake-up and hide them: every frame is judged."""
    ctrl, _ = _controller([frame(0x123, b"\x00")])
    assert ctrl.port.kernel_filters is None
    assert ctrl.drain(0) == 1 and ctrl.unknown_id == 1


def test_arrival_and_latency_are_the_frames_receive_stamp_not_the_read_time() -> None:
    """SocketCAN stamps each frame as the kernel receives it (tests/bus/test_vcan.py checks
    that on vcan0); the nodes take that stamp, so a frame read late (a stall of ours, a
    backlog) keeps the time it came, and the plant's encoder->torque latency is measured
    from it, not from when we got round to reading."""
    stamp = time.time() - 0.25  # the kernel received it 250 ms before we read it
    msg = fb(1)
    msg.timestamp = stamp
    hw, _ = _controller([sync(PLANT_CHALLENGE_ID, "PLANT_CHALLENGE"), msg])
    sample = hw.read(0).sample
    assert sample is not None
    # BusPort maps the wall-clock stamp onto CLOCK_MONOTONIC with the offset it measured
    assert sample.arrival_ns == int(stamp * 1e9) - hw.port._offset_ns  # noqa: SLF001
    assert sample.arrival_ns != 1000  # the injected clock (what "now" would give)

    plant, bus = _plant([])
    sent = JointFeedback()
    plant.sender.write(sent)  # stamped with the plant's clock (5000 ns) by its counter
    echo = sent.counter
    assert plant.sent_ns[echo] == 5000
    torque = frame(TORQUE_ID, make_torque_frame(CODEC, 0, 1.0, 2.0, True, echo_counter=echo,
                                                freshness=EPOCH << 4))
    torque.timestamp = (plant.port._offset_ns + 5000 + 250_000) / 1e9  # noqa: SLF001
    bus.script = [sync(CONTROLLER_CHALLENGE_ID, "CONTROLLER_CHALLENGE"), torque]
    got: list[int] = []
    plant.read(0, lambda c, now: got.append(c.arrival_ns), lambda e: None)
    # the latency the plant logs (arrival - sent_ns[echo]): 250 µs, to the float's resolution
    assert len(got) == 1 and abs(got[0] - plant.sent_ns[echo] - 250_000) <= 1_000


def test_real_time_status_frames_go_out_right_after_the_cycle_lockstep_ones_at_once() -> None:
    """Real time: the cycle's write sends only the torque frame; the status frames follow in
    ``idle`` (the runner's ``after``), and a stop sends them before its zero torques.  In
    lockstep, where nothing calls ``idle``, they go with the torque frame."""
    from controller.contract import Outputs
    from uwarm_common.streams import ControllerStatus

    status_ids = {CODEC[n].frame_id for n in ("CONTROLLER_STATUS", "CONTROLLER_SURFACE",
                                               "CONTROLLER_TRACKING", "CONTROLLER_CHALLENGE",
                                               "CONTROLLER_VERDICT")}
    hw, bus = _controller([])
    hw.write(0, Outputs(1.0, 2.0, True, False, ControllerStatus(), 0))
    assert [fid for fid, _ in bus.sent] == [TORQUE_ID]
    hw.idle(0)
    assert {fid for fid, _ in bus.sent[1:]} == status_ids and len(bus.sent) == 6
    hw.idle(0)
    assert len(bus.sent) == 6  # sent once
    hw.write(0, Outputs(0.0, 0.0, False, True, ControllerStatus(), 0))
    hw.deactivate()
    assert [fid for fid, _ in bus.sent[6:]] == [TORQUE_ID, *[f for f, _ in bus.sent[7:12]],
                                               TORQUE_ID, TORQUE_ID, TORQUE_ID]
    assert {fid for fid, _ in bus.sent[7:12]} == status_ids
    bus2 = ScriptedBus()
    lock = ControllerHardware(bus2, CODEC, counter_max_delta=3, crc_error_limit=2,  # type: ignore[arg-type]
                              clock=lambda: 1000, sampling=Sampling(lockstep=True))
    lock.write(0, Outputs(1.0, 2.0, True, False, ControllerStatus(), 0))
    sent = [fid for fid, _ in bus2.sent]
    assert sent[0] == CODEC["CONTROLLER_CHALLENGE"].frame_id and sent[1] == TORQUE_ID
    assert set(sent[2:]) == status_ids
