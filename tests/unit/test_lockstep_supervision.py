"""``uwarm-hil run --lockstep`` is not timed: a run that keeps stepping, however slowly (a cycle
took 70 ms in the emulated vcan guest), is let finish; one that stops stepping is ended."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import pytest

from uwarm_common.cia402_pdo import SYNC_ID
from uwarm_common.codec import load_codec
from uwarm_hil import run
from uwarm_hil.run import Outcome, supervise

STATUS_ID = load_codec()["CONTROLLER_STATUS"].frame_id
TORQUE_ID = load_codec()["TORQUE_COMMAND"].frame_id


class FakeProcess:
    """A node that runs until told to exit."""

    def __init__(self) -> None:
        self.returncode: int | None = None

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int | None:
        return self.returncode


class SteppingMonitor:
    """The launcher's view of the bus: ACTIVE, and one more cycle frame each time the launcher
    looks, for ``cycles`` looks (then the plant writes its summary and exits), or none."""

    def __init__(self, cycle_id: int, cycles: int, plant: FakeProcess, run_dir: Path) -> None:
        self.codec = load_codec()
        self.state = "ACTIVE"
        self.cycle_id, self.cycles_left = cycle_id, cycles
        self.plant, self.run_dir = plant, run_dir
        self._counts = {STATUS_ID: 1, cycle_id: 0}

    @property
    def counts(self) -> dict[int, int]:
        if self.cycles_left > 0:
            self.cycles_left -= 1
            self._counts[self.cycle_id] += 1
            if self.cycles_left == 0:
                (self.run_dir / "plant_summary.json").write_text(
                    json.dumps({"stop_reason": "duration reached"}))
                self.plant.returncode = 0
        return self._counts


def _supervise(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, profile: str, cycle_id: int,
               cycles: int) -> Outcome:
    plant = FakeProcess()
    monkeypatch.setattr(run, "start", lambda *_: plant)
    monkeypatch.setattr(run, "LOCKSTEP_STALL_S", 0.2)  # the hang bound, shortened
    monitor: Any = SteppingMonitor(cycle_id, cycles, plant, tmp_path)
    args = argparse.Namespace(lockstep=True, profile=profile, duration=1.0, quiet=True,
                              startup_timeout=60.0)
    outcome = Outcome()
    supervise(args, monitor, FakeProcess(), tmp_path, [], [], outcome,  # type: ignore[arg-type]
              t0=run.time.monotonic())
    return outcome


@pytest.mark.parametrize("profile, cycle_id", [("dbc", TORQUE_ID), ("cia402", SYNC_ID)])
def test_a_lockstep_run_that_keeps_stepping_is_let_finish(monkeypatch, tmp_path, profile,
                                                          cycle_id) -> None:
    # the launcher looks every 10 ms: 100 looks outlast the shortened hang bound five times
    outcome = _supervise(monkeypatch, tmp_path, profile, cycle_id, cycles=100)
    assert outcome.problems == [] and outcome.duration_done


@pytest.mark.parametrize("profile, cycle_id", [("dbc", TORQUE_ID), ("cia402", SYNC_ID)])
def test_a_lockstep_run_that_stops_stepping_is_ended(monkeypatch, tmp_path, profile,
                                                     cycle_id) -> None:
    outcome = _supervise(monkeypatch, tmp_path, profile, cycle_id, cycles=0)
    assert len(outcome.problems) == 1 and "lockstep run hung: no cycle for 0.2 s" in \
        outcome.problems[0], outcome.problems
    assert not outcome.duration_done
