"""Ctrl-C on a command with worker processes (campaign, paper, pareto, compare): the workers
still running a job end at once, not when their job does (issue 26: a campaign's Ctrl-C came
back after 37 s, the time of its chunks)."""

from __future__ import annotations

import signal
import time
from concurrent.futures import wait

import pytest

from uwarm_hil.experiments.pool import interruptible_pool


def _sleep(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def test_an_interrupt_ends_the_running_workers() -> None:
    with pytest.raises(KeyboardInterrupt), interruptible_pool(2) as pool:  # noqa: PT012
        wait([pool.submit(_sleep, 0.0) for _ in range(2)])  # the workers are up
        futures = [pool.submit(_sleep, 600.0) for _ in range(2)]
        while not all(f.running() for f in futures):  # both handed to a worker
            time.sleep(0.01)
        workers = list(pool._processes.values())
        assert len(workers) == 2
        raise KeyboardInterrupt  # (Ctrl-C, mid-block)
    end = time.monotonic() + 60  # a bound for a loaded host, far below the jobs' 600 s
    for proc in workers:
        # (the executor's own thread may be the one that reaps it: wait for its exit code)
        while proc.exitcode is None and time.monotonic() < end:
            proc.join(timeout=0.1)
        assert proc.exitcode == -signal.SIGTERM, proc.exitcode
