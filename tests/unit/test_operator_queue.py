"""The controller's operator queue: a stop is never queued, never displaced, never reordered
behind what came after it; a full queue displaces its oldest command, counted."""

from __future__ import annotations

import can

from controller.contract import MAX_EVENTS, OperatorQueue, Sampling
from controller.hardware import ControllerHardware
from controller.supervisor import Supervisor
from uwarm_common.codec import load_codec
from uwarm_common.frames import make_operator_frame
from uwarm_common.protocol import OpCommand, Refusal, State

CODEC = load_codec()
OPERATOR_ID = CODEC["OPERATOR_COMMAND"].frame_id


class Recorder:
    """A supervisor stand-in that keeps what it was handed, in order."""

    def __init__(self) -> None:
        self.got: list[tuple[str, int]] = []

    def command(self, command: int, law: int, feedback_healthy: bool) -> Refusal:
        self.got.append(("command", command))
        return Refusal.NONE

    def refused_before(self, command: int, why: Refusal) -> None:
        self.got.append(("refused", command))


def _delivered(q: OperatorQueue) -> list[tuple[str, int]]:
    r = Recorder()
    q.deliver(r, True)
    assert not q.pending  # emptied
    return r.got


def test_an_estop_behind_fifty_commands_is_delivered_and_the_oldest_are_displaced() -> None:
    q = OperatorQueue()
    for i in range(50):
        q.push(OpCommand.START_TRAJECTORY if i % 2 else OpCommand.SELECT_LAW, i, 0)
    q.push(OpCommand.ESTOP, 0, 0)
    assert q.displaced == 50 - MAX_EVENTS and q.stops == 1
    got = _delivered(q)
    # the newest MAX_EVENTS commands (in order), then the stop that came after them
    assert got[-1] == ("command", OpCommand.ESTOP)
    assert len(got) == MAX_EVENTS + 1
    assert [c for _, c in got[:-1]] == [OpCommand.START_TRAJECTORY if i % 2
                                        else OpCommand.SELECT_LAW for i in range(42, 50)]


def test_commands_after_a_stop_still_run_after_it_and_a_full_queue_never_moves_it() -> None:
    q = OperatorQueue(size=3)
    q.push(OpCommand.RESET, 0, 0)  # before the stop: must not run after it
    q.push(OpCommand.ESTOP, 0, 0)
    for _ in range(4):  # after the stop; the queue overflows: the oldest goes first
        q.push(OpCommand.ENABLE, 0, 0)
    got = _delivered(q)
    # RESET (arrived before the ESTOP) was displaced; the ESTOP is first, the 3 newest follow
    assert got == [("command", OpCommand.ESTOP)] + [("command", OpCommand.ENABLE)] * 3
    assert q.displaced == 2


def test_the_strongest_stop_of_a_cycle_is_applied_in_the_place_of_the_last_one() -> None:
    q = OperatorQueue()
    q.push(OpCommand.ESTOP, 0, 0)
    q.push(OpCommand.RESET, 0, 0)
    q.push(OpCommand.DISABLE, 0, 0)
    # a reordering that can only stop harder: RESET, then the ESTOP (stronger than DISABLE)
    assert _delivered(q) == [("command", OpCommand.RESET), ("command", OpCommand.ESTOP)]
    q.push(OpCommand.DISABLE, 0, 0)
    assert _delivered(q) == [("command", OpCommand.DISABLE)]


def test_refusals_are_queued_and_delivered_as_refusals() -> None:
    q = OperatorQueue()
    q.push(OpCommand.ENABLE, 0, int(Refusal.BAD_MAC))
    q.push(OpCommand.DISABLE, 0, 0)
    assert _delivered(q) == [("refused", OpCommand.ENABLE), ("command", OpCommand.DISABLE)]


def test_the_supervisor_ends_in_estop_whatever_the_flood_before_it() -> None:
    """With the real supervisor: ACTIVE, 50 ENABLE/RESET/SELECT_LAW frames, then ESTOP."""
    sup = Supervisor(known_laws=frozenset({0, 1}), law=0)
    sup.observe(True, True, False, False)
    sup.command(OpCommand.ENABLE, 0, True)
    assert sup.state == State.ACTIVE
    q = OperatorQueue()
    cycle = (OpCommand.ENABLE, OpCommand.RESET, OpCommand.SELECT_LAW, OpCommand.RESET)
    for i in range(50):
        q.push(cycle[i % 4], 1, 0)
    q.push(OpCommand.ESTOP, 0, 0)
    q.deliver(sup, True)
    assert sup.state == State.ESTOP


def test_the_hardware_takes_an_estop_behind_a_burst_of_frames_in_one_read() -> None:
    """Byte-level: 50 valid operator frames and an ESTOP, all waiting in one read."""
    frames = [make_operator_frame(CODEC, k % 16, OpCommand.START_TRAJECTORY) for k in range(50)]
    frames.append(make_operator_frame(CODEC, 50 % 16, OpCommand.ESTOP))
    script = [can.Message(arbitration_id=OPERATOR_ID, data=f, is_extended_id=False)
              for f in frames]

    class Bus:
        def recv(self, timeout: float = 0.0) -> can.Message | None:
            return script.pop(0) if script else None

        def send(self, msg: can.Message) -> None:
            pass

    hw = ControllerHardware(Bus(), CODEC, counter_max_delta=3, crc_error_limit=2,  # type: ignore[arg-type]
                            clock=lambda: 1000, sampling=Sampling())
    inputs = hw.read(0)
    assert inputs.rejected == 0  # nothing rejected: every frame passed its E2E check
    assert hw.rx_operator.accepted == 51
    # the newest MAX_EVENTS commands, then the latched stop in the place it arrived
    assert [c.command for c in inputs.commands] == \
        [OpCommand.START_TRAJECTORY] * MAX_EVENTS + [OpCommand.ESTOP]
    assert not hw.operator.pending  # handed over: read twice, the commands come once
    assert hw.read(0).commands == ()
    summary = hw.frames_summary()
    assert summary["operator_displaced"] == 50 - MAX_EVENTS
    assert summary["operator_stops"] == 1
