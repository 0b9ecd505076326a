"""Periods between feedback samples from the frames' arrival times (controller.contract)."""

from __future__ import annotations

import random

from controller.contract import FeedbackClock

T = 1_000_000  # 1 ms in ns


def test_on_time_frames_count_as_the_counter_says_whatever_the_jitter() -> None:
    clock = FeedbackClock(T)
    rng = random.Random(3)
    assert clock.periods(1, 5 * T) == 1
    for n in range(6, 2000):
        assert clock.periods(1, n * T + rng.randrange(int(0.45 * T))) == 1
    assert clock.corrected == 0


def test_a_stalled_plant_one_counter_step_nine_periods_later_is_nine_periods() -> None:
    clock = FeedbackClock(T)
    for n in range(100):
        clock.periods(1, n * T + 200_000)
    assert clock.periods(1, 108 * T + 260_000) == 9  # the plant sent nothing for 8 ticks
    assert clock.periods(1, 109 * T + 190_000) == 1  # and the grid goes on
    assert clock.corrected == 1


def test_frames_lost_on_the_bus_keep_the_counter_s_count() -> None:
    clock = FeedbackClock(T)
    for n in range(50):
        clock.periods(1, n * T)
    assert clock.periods(3, 52 * T) == 3
    # the counter is a lower bound: an early stamp does not shorten the gap
    assert clock.periods(2, 53 * T) == 2
    assert clock.periods(1, 55 * T) == 1


def test_reset_starts_a_new_grid() -> None:
    clock = FeedbackClock(T)
    for n in range(10):
        clock.periods(1, n * T)
    clock.reset()
    assert clock.periods(1, 10_000 * T + 400_000) == 1  # the first sample after a reset
    assert clock.periods(1, 10_001 * T + 400_000) == 1
