"""The in-process pair the XCP tests compare runs with: its run does not depend on the host.

The plant's lockstep re-sends its feedback frame when the reply is late by the wall clock
(frames lost between processes); in one thread over virtual CAN nothing is lost, and a
re-sent frame is a cycle more than the run it is compared with has (test_pyxcp failed so
at load 10-20: torques differing before the logged change)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.xcp.pair import Pair

STALL_NS = 1_500_000_000  # longer than the plant's default re-send limit (1 s)


def _run(run_dir: Path, stall_at: int | None) -> np.ndarray:
    pair = Pair(run_dir)
    io = pair.plant.io
    clock = io.clock

    def stalled() -> int:  # the host took the thread away for 1.5 s at that cycle
        late = stall_at is not None and pair.ctrl.runner.cycles >= stall_at
        return clock() + (STALL_NS if late else 0)
    io.clock = stalled
    pair.run_to(400)
    pair.close()
    return np.genfromtxt(run_dir / "controller_trace.csv", delimiter=",", names=True)


def test_a_host_stall_changes_nothing_in_the_pairs_run(tmp_path) -> None:
    stalled = _run(tmp_path / "stalled", 200)
    plain = _run(tmp_path / "plain", None)
    assert len(stalled) == len(plain) >= 390
    assert np.array_equal(stalled["t"], plain["t"])
    assert np.array_equal(stalled["tau1"], plain["tau1"])
    assert np.array_equal(stalled["tau2"], plain["tau2"])
    assert np.count_nonzero(plain["tau1"]) > 300  # ACTIVE: torques that could differ
