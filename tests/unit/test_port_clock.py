"""The wall/monotonic offset that turns kernel receive stamps into the node's clock is taken
from the tightest bracketed reading: a preemption between two clock reads must not shift
every arrival stamp by its length."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from uwarm_common import port


def test_a_preempted_reading_does_not_set_the_offset(monkeypatch: pytest.MonkeyPatch) -> None:
    # true offset 1_000_000_000 ns; the first reading is preempted for 5 ms after the wall read
    mono: Iterator[int] = iter([100, 5_000_100, 6_000_000, 6_000_002, 7_000_000, 7_000_004,
                                8_000_000, 8_000_010, 9_000_000, 9_000_006])
    wall: Iterator[int] = iter([1_000_000_100, 1_006_000_001, 1_007_000_002, 1_008_000_005,
                                1_009_000_003])
    monkeypatch.setattr(port, "now_ns", lambda: next(mono))
    monkeypatch.setattr(port.time, "time_ns", lambda: next(wall))
    offset = port.wall_minus_monotonic_ns()
    assert offset == 1_000_000_000  # the 2 ns bracket's reading; the first would be -2.5 ms off


def test_the_real_clocks_agree_within_a_bracket() -> None:
    import time

    a = port.wall_minus_monotonic_ns()
    b = time.time_ns() - time.monotonic_ns()
    assert abs(a - b) < 50_000_000  # same clocks (a VM's preemption aside): not a unit error
