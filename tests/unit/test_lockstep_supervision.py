"""``uwarm-hil run --lockstep`` is not timed: a run that keeps stepping, however slowly (a cycle
took 70 ms in the emulated vcan guest), is let finish; one that stops stepping is ended."""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from pathlib import Path
from typing import Any

import pytest

from uwarm_common.cia402_pdo import SYNC_ID
from uwarm_common.codec import load_codec
from uwarm_hil.launch import supervise as run
from uwarm_hil.launch.supervise import Outcome, supervise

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
    monitor: Any = SteppingMonitor(cycle_id, cycles, plant, tmp_path)
    args = argparse.Namespace(lockstep=True, profile=profile, duration=1.0, quiet=True,
                              startup_timeout=60.0, lockstep_timeout=0.2)  # --lockstep-timeout
    outcome = Outcome()
    supervise(args, monitor, FakeProcess(), tmp_path, [], [], outcome,  # type: ignore[arg-type]
              t0=time.monotonic())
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
    hung = "lockstep run hung: no cycle for 0.2 s (--lockstep-timeout; "
    assert len(outcome.problems) == 1 and hung in outcome.problems[0], outcome.problems
    assert not outcome.duration_done


def test_the_hang_bound_is_a_flag_a_user_can_raise_or_lower(tmp_path) -> None:
    """Issue 26: under emulation a lockstep run gave up after a fixed 60 s.  As a user types
    it: the pair frozen (SIGSTOP) while stepping, `--lockstep-timeout 8` ends the run, with
    that bound named, exit 1, well before the 60 s default would (1-3 s is too short on a
    loaded host: the first cycles after ACTIVE took longer there)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from uwarm_common.netns import unshare_prefix

    if unshare_prefix() is None:
        pytest.skip("cannot create an isolated network namespace for the demo bus")
    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    proc = subprocess.Popen([sys.executable, "-m", "uwarm_hil.cli", "run", "--lockstep",
                             "--duration", "600", "--no-report", "--no-realtime",
                             "--lockstep-timeout", "8", "--out", str(out)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    plant = None
    try:
        end = time.monotonic() + 240
        # stepping: 500 torque frames (ID 100) in the bus log, the plant's pid known
        while time.monotonic() < end and proc.poll() is None and (
                plant is None or _frames(out / "bus.log", " 100#") < 500):
            plant = plant or _pid_of(b"plant_emulator.cli", str(out).encode())
            time.sleep(0.05)
        assert plant is not None and proc.poll() is None, "the run never stepped"
        controller = _pid_of(b"controller.cli", str(out).encode())
        assert controller is not None
        # a hung pair: both frozen (the plant alone: the controller's own 5 s lockstep
        # feedback timeout would fault it first, and the launcher end on that FAULT)
        frozen = (controller, plant)
        for pid in frozen:
            os.kill(pid, signal.SIGSTOP)
        # the launcher gives up and sends the controller SIGTERM: then both may go on
        # (frozen, they would hold it for the launcher's 10 s stop bound)
        while proc.poll() is None and not _pending(controller):
            time.sleep(0.05)
        for pid in frozen:
            os.kill(pid, signal.SIGCONT)
        stdout, _ = proc.communicate(timeout=120)
    finally:
        for pid in (plant, _pid_of(b"controller.cli", str(out).encode())):
            if pid is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGCONT)
        if proc.poll() is None:
            proc.kill()
    summary = json.loads((out / "summary.json").read_text())
    assert proc.returncode == 1, stdout
    assert any("lockstep run hung: no cycle for 8 s (--lockstep-timeout; " in p
               for p in summary["problems"]), summary["problems"]


def test_ctrl_c_gives_the_prompt_back_without_drawing_the_plots(tmp_path) -> None:
    """Issue 26 ("the prompt came back 19 s after Ctrl-C"): measured 40-44 s at load 13-15,
    of which 35 s were the plots and the report the launcher drew after the signal; 5-6 s
    without them.  As a user types it: Ctrl-C (SIGINT) once the pair steps: exit 130, the
    summary, no plots, and the line that says how to make them."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from uwarm_common.netns import unshare_prefix

    if unshare_prefix() is None:
        pytest.skip("cannot create an isolated network namespace for the demo bus")
    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    proc = subprocess.Popen([sys.executable, "-m", "uwarm_hil.cli", "run", "--lockstep",
                             "--duration", "600", "--no-realtime", "--out", str(out)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        end = time.monotonic() + 240
        while time.monotonic() < end and proc.poll() is None and \
                _frames(out / "bus.log", " 100#") < 500:
            time.sleep(0.05)
        assert proc.poll() is None, "the run never stepped"
        proc.send_signal(signal.SIGINT)
        stdout, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stdout
    assert json.loads((out / "summary.json").read_text())["problems"][0] == "stopped by SIGINT"
    assert f"report: skipped (stopped by SIGINT; `uwarm-hil report {out}` makes it)" in stdout
    assert not (out / "report.html").exists() and not list(out.glob("*.png"))
    assert "Traceback" not in stdout


def _frames(log: Path, text: str) -> int:
    try:
        return log.read_text(errors="replace").count(text)
    except OSError:
        return 0


def _pid_of(*words: bytes) -> int | None:
    """A process whose command line has every word (``None``: none yet)."""
    import os

    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if all(w in cmd for w in words):
            return int(pid)
    return None


def _pending(pid: int) -> bool:
    """The launcher's SIGTERM waits for the (stopped) process."""
    import signal

    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return True  # gone
    bit = 1 << (signal.SIGTERM - 1)
    return any(line.startswith(("SigPnd:", "ShdPnd:")) and int(line.split()[1], 16) & bit
               for line in status.splitlines())
