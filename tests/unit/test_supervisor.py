"""The controller's lifecycle, transition by transition, and every refusal with its reason."""

from __future__ import annotations

import pytest

from controller.contract import Inputs
from controller.supervisor import Supervisor
from uwarm_common.protocol import FaultReason, OpCommand, Refusal, State

LAWS = frozenset({0, 1, 2})
S, C, F, R = State, OpCommand, FaultReason, Refusal


def _in(state: State, fault: FaultReason = FaultReason.NONE) -> Supervisor:
    sup = Supervisor(known_laws=LAWS, law=2)
    sup.state, sup.fault = state, fault
    return sup


# (state before, command, law, feedback healthy) -> (state after, refusal)
COMMANDS = [
    (S.READY, C.ENABLE, 0, True, S.ACTIVE, R.NONE),
    (S.READY, C.ENABLE, 0, False, S.READY, R.FEEDBACK_NOT_FRESH),
    (S.FAULT, C.ENABLE, 0, True, S.ACTIVE, R.NONE),
    (S.FAULT, C.ENABLE, 0, False, S.FAULT, R.FEEDBACK_NOT_FRESH),
    (S.INIT, C.ENABLE, 0, True, S.INIT, R.STATE_FORBIDS),
    (S.ESTOP, C.ENABLE, 0, True, S.ESTOP, R.STATE_FORBIDS),  # latched: RESET first
    (S.ACTIVE, C.ENABLE, 0, True, S.ACTIVE, R.STATE_FORBIDS),
    (S.ACTIVE, C.DISABLE, 0, True, S.READY, R.NONE),
    (S.READY, C.DISABLE, 0, True, S.READY, R.NONE),
    (S.INIT, C.ESTOP, 0, False, S.ESTOP, R.NONE),  # stopping never needs anything
    (S.ACTIVE, C.ESTOP, 0, True, S.ESTOP, R.NONE),
    (S.FAULT, C.ESTOP, 0, True, S.ESTOP, R.NONE),
    (S.ESTOP, C.RESET, 0, False, S.READY, R.NONE),
    (S.FAULT, C.RESET, 0, False, S.READY, R.NONE),
    (S.READY, C.RESET, 0, True, S.READY, R.STATE_FORBIDS),
    (S.ACTIVE, C.RESET, 0, True, S.ACTIVE, R.STATE_FORBIDS),
    (S.READY, C.SELECT_LAW, 0, True, S.READY, R.NONE),
    (S.ACTIVE, C.SELECT_LAW, 0, True, S.ACTIVE, R.LAW_WHILE_ACTIVE),
    (S.READY, C.SELECT_LAW, 9, True, S.READY, R.UNKNOWN_LAW),
    (S.READY, 15, 0, True, S.READY, R.UNKNOWN_COMMAND),
]


@pytest.mark.parametrize("before, command, law, healthy, after, refusal", COMMANDS)
def test_operator_commands(before, command, law, healthy, after, refusal) -> None:
    sup = _in(before)
    assert sup.command(command, law, healthy) == refusal
    assert sup.state == after
    assert sup.last_refusal == refusal
    if refusal != R.NONE:
        assert sup.refusals[refusal] == 1
        assert sup.events[-1]["event"].startswith("refused") and refusal.name in \
            sup.events[-1]["event"]  # never silent


def test_entering_active_asks_for_a_fresh_law_state_and_clears_the_fault() -> None:
    sup = _in(S.FAULT, F.COUNTER_JUMP)
    sup.command(C.ENABLE, 0, True)
    assert sup.state == S.ACTIVE and sup.fault == F.NONE
    decision = sup.step(0, Inputs(None, (), F.NONE, True, 0))
    assert decision.activated  # the owner starts the law afresh; nothing to clear
    assert not sup.step(0, Inputs(None, (), F.NONE, True, 0)).activated  # once


def test_select_law_is_carried_out_outside_motion() -> None:
    sup = _in(S.READY)
    sup.command(C.SELECT_LAW, 0, True)
    assert sup.law == 0
    assert sup.between(0, Inputs(None, (), F.NONE, True, 0), 0).law == 0  # to be loaded


# (state, fault verdict) -> state after
VERDICTS = [
    (S.ACTIVE, F.CRC_ERRORS, S.FAULT), (S.READY, F.COUNTER_JUMP, S.FAULT),
    (S.INIT, F.CRC_ERRORS, S.INIT), (S.ESTOP, F.NON_FINITE, S.ESTOP),
    (S.FAULT, F.COUNTER_JUMP, S.FAULT),
]


@pytest.mark.parametrize("before, verdict, after", VERDICTS)
def test_fault_verdicts(before, verdict, after) -> None:
    sup = _in(before)
    sup.fault_verdict(verdict)
    assert sup.state == after
    if after == S.FAULT and before != S.FAULT:
        assert sup.fault == verdict


# observe(seen, healthy, plant watchdog, plant fault) from a state -> state, fault
OBSERVATIONS = [
    (S.INIT, False, (False, False, True, False), S.INIT, F.NONE),
    (S.INIT, False, (True, True, True, False), S.READY, F.NONE),
    (S.INIT, True, (True, True, False, False), S.ACTIVE, F.NONE),  # auto-enable
    (S.INIT, True, (True, True, True, False), S.READY, F.NONE),  # not while plant tripped
    (S.ACTIVE, False, (False, False, False, False), S.FAULT, F.FEEDBACK_STALE),
    (S.ACTIVE, False, (True, True, False, True), S.FAULT, F.PLANT_FAULT),
    (S.ACTIVE, False, (True, True, True, False), S.ACTIVE, F.NONE),
]


@pytest.mark.parametrize("before, auto, inputs, after, fault", OBSERVATIONS)
def test_observations(before, auto, inputs, after, fault) -> None:
    sup = Supervisor(enable_on_start=auto, known_laws=LAWS)
    sup.state = before
    sup.observe(*inputs)
    assert (sup.state, sup.fault) == (after, fault)


def test_auto_enable_happens_once() -> None:
    sup = Supervisor(enable_on_start=True, known_laws=LAWS)
    sup.observe(True, True, False, False)
    sup.command(C.DISABLE, 0, True)
    sup.observe(True, True, False, False)
    assert sup.state == S.READY  # a later DISABLE is respected


def test_shutdown_leaves_active() -> None:
    sup = _in(S.ACTIVE)
    sup.shutdown(0)
    assert sup.state == S.READY
