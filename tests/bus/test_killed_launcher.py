"""The run's summary is written by whoever survives: SIGKILL the inner launcher (the one in
the isolated namespace that runs the nodes and the recorder) mid-run; the nodes stop in
order and the outer launcher writes summary.json from what they left (issue 27, finding 7)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from uwarm_common.netns import unshare_prefix
from uwarm_common.runlog import PARTIAL_SUFFIX, ROOM_PREFIX

from .host_gate import needs_realtime, on_a_realtime_host

PY = sys.executable
RUN = [PY, "-m", "uwarm_hil.cli", "run"]

pytestmark = pytest.mark.netns


def inner_launcher_pid(out: Path) -> int | None:
    """The launcher re-run inside the namespace: ``python -m uwarm_hil.cli run ... -i
    udp_multicast --out OUT`` (not nsinit or unshare, whose command lines contain it)."""
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in argv if a]
        if words[1:4] == ["-m", "uwarm_hil.cli", "run"] and "udp_multicast" in words \
                and str(out) in words:
            return int(pid)
    return None


def wait_for(predicate, timeout: float, proc: subprocess.Popen[bytes]) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_a_killed_inner_launcher_still_leaves_a_summary(tmp_path) -> None:
    if unshare_prefix() is None:
        pytest.skip("cannot create an isolated network namespace")
    on_a_realtime_host(_killed_launcher, tmp_path)


def _killed_launcher(out: Path) -> None:
    err = out.parent / "stderr.txt"
    with err.open("w") as fh:
        proc = subprocess.Popen([*RUN, "--duration", "120", "--out", str(out), "--no-report"],
                                stdout=subprocess.DEVNULL, stderr=fh)
    try:
        # the kill is meant for a pair that runs: one the host stopped first ended itself
        needs_realtime(wait_for(lambda: "ACTIVE" in err.read_text(errors="replace"), 120,
                                proc), err.read_text())
        inner = inner_launcher_pid(out)
        assert inner is not None
        os.kill(inner, signal.SIGKILL)
        code = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = err.read_text(errors="replace")
    assert code == 128 + signal.SIGKILL, text
    assert "Traceback" not in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] is False and summary["launcher_exit"] == 137
    assert "killed by SIGKILL" in summary["problems"][0]
    assert "without a summary" in text.strip().splitlines()[-1]
    # the nodes stopped in order on the launcher's death and saved their own stories
    ctrl, plant = summary["nodes"]["controller"], summary["nodes"]["plant"]
    assert ctrl["stop_reason"] == "stopped by signal" and ctrl["cycles"] > 0, ctrl
    assert plant["steps"] > 0 and not ctrl["save_errors"] and not plant["save_errors"]
    assert (out / "controller_timing.csv").exists() and (out / "plant_trace.csv").exists()
    # nothing a killed process leaves: partial logs, temp files, summary room
    assert not list(out.glob(f"*{PARTIAL_SUFFIX}")) and not list(out.glob("*.tmp"))
    assert not list(out.glob(f"{ROOM_PREFIX}*"))
