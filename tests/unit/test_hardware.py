"""The hardware interfaces, byte for byte, on a scripted bus: frames in, typed values out."""

from __future__ import annotations

from typing import Any

import can
import pytest

from controller.hardware import ControllerHardware
from plant_emulator.faults import BusFaults
from plant_emulator.hardware import LOST_ON_BUS, PlantHardware
from uwarm_common.codec import load_codec
from uwarm_common.frames import (
    JointFeedback,
    make_feedback_frame,
    make_operator_frame,
    make_torque_frame,
)
from uwarm_common.protocol import FaultReason, OpCommand

CODEC = load_codec()
TORQUE_ID = CODEC["TORQUE_COMMAND"].frame_id
FEEDBACK_ID = CODEC["ENCODER_FEEDBACK"].frame_id
OPERATOR_ID = CODEC["OPERATOR_COMMAND"].frame_id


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
                              clock=lambda: 1000), bus


def test_controller_reads_feedback_and_operator_events_as_typed_values() -> None:
    hw, _ = _controller([
        frame(FEEDBACK_ID, make_feedback_frame(CODEC, 4, 1234, -77, plant_fault=True)),
        frame(OPERATOR_ID, make_operator_frame(CODEC, 0, OpCommand.SELECT_LAW, 1)),
        frame(TORQUE_ID, bytes(8)),  # our own echo: known traffic, not rejected
    ])
    assert hw.read(0) == 0
    fb = hw.feedback
    assert (fb.counter, fb.counts1, fb.counts2, fb.plant_fault, fb.watchdog_tripped) == \
        (4, 1234, -77, True, False)
    assert hw.fresh and fb.arrival_ns == 1000  # no receive timestamp: now
    assert hw.n_events == 1 and (hw.events[0].command, hw.events[0].law) == (4, 1)


def test_controller_writes_the_torque_frame_answering_the_last_feedback() -> None:
    hw, bus = _controller([frame(FEEDBACK_ID, make_feedback_frame(CODEC, 7, 0, 0))])
    hw.read(0)
    hw.torque_frames.tx.counter = 3
    hw.write_torque(12.5, -4.25, True)
    assert bus.sent == [(TORQUE_ID, bytes.fromhex("9c736a18b3f70100"))]


def test_controller_never_dies_on_a_frame_and_counts_each_rejection() -> None:
    good = make_feedback_frame(CODEC, 0, 0, 0)
    bad_crc = bytes([good[0] ^ 1]) + good[1:]
    hw, _ = _controller([
        can.CanOperationError("DLC 8 does not match data length 5"),  # python-can refused it
        frame(0x7AB, bytes(8)),  # unknown ID
        frame(FEEDBACK_ID, good, is_extended_id=True),  # not a classic 11-bit data frame
        frame(FEEDBACK_ID, good[:5]),  # short
        frame(FEEDBACK_ID, bad_crc), frame(FEEDBACK_ID, bad_crc),
    ])
    total = 0
    while hw.port.bus.script:  # type: ignore[attr-defined]
        total += hw.read(0)  # a receive error ends one read; the next goes on
    assert total == 6 and hw.rejected_total() == 6
    r = hw.frames_summary()["rejected"]
    assert (r["RECEIVE_ERROR"], r["UNKNOWN_ID"], r["NOT_DATA"], r["BAD_DLC"], r["BAD_CRC"]) == \
        (1, 1, 1, 1, 2)
    assert hw.verdict == FaultReason.CRC_ERRORS  # two in a row = the configured limit
    assert "DLC 8" in hw.port.last_error


def test_controller_counter_jump_is_a_verdict() -> None:
    hw, _ = _controller([frame(FEEDBACK_ID, make_feedback_frame(CODEC, 0, 0, 0)),
                         frame(FEEDBACK_ID, make_feedback_frame(CODEC, 9, 0, 0))])
    hw.read(0)
    assert hw.verdict == FaultReason.COUNTER_JUMP


def _plant(script: list[Any], faults: BusFaults | None = None,
           lockstep: bool = False) -> tuple[PlantHardware, ScriptedBus]:
    bus = ScriptedBus(script)
    return PlantHardware(bus, CODEC, 3, faults or BusFaults(), lockstep,  # type: ignore[arg-type]
                         clock=lambda: 5000), bus


def test_plant_reads_torque_and_operator_frames() -> None:
    torques: list[tuple[float, float, bool, int]] = []
    ops: list[int] = []
    hw, _ = _plant([frame(TORQUE_ID, make_torque_frame(CODEC, 0, 12.5, -4.25, True, 7)),
                    frame(OPERATOR_ID, make_operator_frame(CODEC, 0, OpCommand.ESTOP)),
                    frame(0x123, b"\x00")])
    rejected = hw.read(0, lambda c, now: torques.append((c.tau1, c.tau2, c.enable,
                                                         c.echo_counter)),
                       lambda e: ops.append(e.command))
    assert torques == [(12.5, -4.25, True, 7)] and ops == [OpCommand.ESTOP]
    assert rejected == 1 and hw.unknown_id == 1


def test_plant_writes_feedback_and_remembers_when() -> None:
    hw, bus = _plant([])
    fb = JointFeedback()
    fb.counts1, fb.counts2, fb.watchdog_tripped, fb.lockstep = 262144, -131072, True, True
    hw.feedback_frames.tx.counter = 9
    assert hw.write_feedback(fb)
    assert bus.sent == [(FEEDBACK_ID, bytes.fromhex("a0590000040000fe"))]
    assert fb.counter == 9 and hw.sent_ns[9] == 5000


@pytest.mark.parametrize("seed", range(3))
def test_plant_lockstep_reports_a_torque_frame_lost_on_the_emulated_bus(seed) -> None:
    hw, _ = _plant([frame(TORQUE_ID, make_torque_frame(CODEC, 0, 1.0, 1.0, True, 2))],
                   BusFaults(drop_rate=1.0, seed=seed), lockstep=True)
    assert hw.read_one(0.0) == (LOST_ON_BUS, False)
    assert hw.injector.counts["rx_dropped"] == 1
