"""The MAC budget: a flood of forged MACs costs a bounded number of CMAC checks per
millisecond; the frames beyond it are refused unchecked and counted; a stop needs no budget."""

from __future__ import annotations

import os
import time

import pytest

from uwarm_common.codec import load_codec
from uwarm_common.protocol import OpCommand, OpTarget, Refusal
from uwarm_common.secoc import (
    MAC_CHECKS_PER_MS,
    CommandVerifier,
    MacBudget,
    OperatorGate,
    make_command,
    truncated_mac,
)

CODEC = load_codec()
OP = CODEC["OPERATOR_COMMAND"]
KEY = bytes(range(16))
MS = 1_000_000


def _forged(counter: int) -> bytes:
    """A valid-CRC ENABLE with a random MAC (the 2 kHz flood's frame)."""
    return make_command(OP, counter, OpCommand.ENABLE, 0, OpTarget.CONTROLLER,
                        int.from_bytes(os.urandom(4), "little"), os.urandom(16))


def test_the_budget_refills_with_time_and_never_beyond_one_millisecond() -> None:
    b = MacBudget(0, per_ms=10)
    assert b.take(10, 0) and not b.take(1, 0) and b.refused == 1
    assert not b.take(2, MS // 10) and b.take(1, MS // 10)  # 0.1 ms: one check back
    b.refund(1)
    assert b.take(1, MS // 10)
    assert b.take(10, 50 * MS) and not b.take(1, 50 * MS)  # a long pause: still only 10
    with pytest.raises(ValueError):
        MacBudget(0, per_ms=0)


def test_a_forged_mac_flood_is_checked_within_the_budget_and_the_rest_counted() -> None:
    gate = OperatorGate(OP, KEY, OpTarget.CONTROLLER, 0)
    worst = 1 + gate.nonces.previous.maxlen  # type: ignore[operator]
    now, sent, checked = 0, 0, 0
    for ms in range(1, 101):  # 100 ms of the flood: 20 frames in each millisecond
        now = ms * MS
        for _ in range(20):
            verdict = gate.judge(_forged(sent), now)
            sent += 1
            if verdict is not None:
                assert verdict.refusal in (Refusal.BAD_MAC, Refusal.STALE_NONCE)
                checked += 1
    # every frame counted once: fully checked (refused BAD_MAC) or refused unchecked
    assert gate.rx.accepted + gate.over_budget == sent == 2000
    assert gate.rx.accepted == checked
    # the checks paid for: at most one millisecond's budget per millisecond (+ the first cap)
    assert checked * worst <= MAC_CHECKS_PER_MS * 101
    assert checked >= 100 * (MAC_CHECKS_PER_MS // worst)  # the budget was used, not starved
    # a genuine operator, 1 ms after the flood: the budget has refilled, the nonce is fresh
    now += MS
    frame = make_command(OP, sent, OpCommand.ENABLE, 0, OpTarget.CONTROLLER,
                         gate.nonces.current, KEY)
    verdict = gate.judge(frame, now)
    assert verdict is not None and verdict.accepted


def test_a_spent_budget_never_delays_a_stop_nor_rotates_the_nonce() -> None:
    gate = OperatorGate(OP, KEY, OpTarget.CONTROLLER, 0)
    counter = 0
    while gate.over_budget == 0:  # spend it, in one instant
        gate.judge(_forged(counter), MS)
        counter += 1
    nonce = gate.nonces.current
    assert gate.judge(_forged(counter), MS) is None  # refused unchecked...
    assert gate.nonces.current == nonce  # ...and nothing judged: the nonce stays
    for command in (OpCommand.ESTOP, OpCommand.DISABLE):
        counter += 1
        verdict = gate.judge(make_command(OP, counter, command), MS)
        assert verdict is not None and verdict.accepted and verdict.command == command


def test_the_prepared_cmac_equals_the_reference_and_costs_less(capsys) -> None:
    """The verifier's copied CMAC context gives RFC 4493's tags; its cost per check is what
    the budget's arithmetic (secoc.MAC_CHECKS_PER_MS) is based on: printed, not asserted."""
    v = CommandVerifier(OP, KEY, OpTarget.CONTROLLER)
    for nonce in (0, 1, 0xDEADBEEF, 0xFFFFFFFF):
        assert v._mac(nonce, 1, 2, 1) == truncated_mac(KEY, nonce, OP.data_id, 1, 2, 1)
    n = 5000
    t0 = time.perf_counter_ns()
    for i in range(n):
        v._mac(i, 1, 0, 1)
    prepared = (time.perf_counter_ns() - t0) / n / 1000
    t0 = time.perf_counter_ns()
    for i in range(n):
        truncated_mac(KEY, i, OP.data_id, 1, 0, 1)
    fresh = (time.perf_counter_ns() - t0) / n / 1000
    frame = _forged(1)
    previous = tuple(range(8))
    t0 = time.perf_counter_ns()
    for _ in range(n // 10):
        v.verify(frame, (5, 6), previous)
    worst = (time.perf_counter_ns() - t0) / (n // 10) / 1000
    with capsys.disabled():
        print(f"\nCMAC check: prepared {prepared:.2f} us, fresh context {fresh:.2f} us; "
              f"a forged frame's worst case (10 checks) {worst:.1f} us")
