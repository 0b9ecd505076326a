"""The same exchanges on SocketCAN vcan0, where the machine has it (skipped here)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.vcan


def test_bustest_on_vcan0(vcan0) -> None:
    r = subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "bustest", "-i", "socketcan",
                        "-c", vcan0, "--count", "10000"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    ini = json.loads(r.stdout)["initiator"]
    assert ini["replies"] + ini["timeouts"] == 10000 and ini["replies"] >= 9990


def test_lockstep_run_on_vcan0(vcan0, tmp_path) -> None:
    r = subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "run", "--lockstep", "-i",
                        "socketcan", "-c", vcan0, "--duration", "1", "--out",
                        str(tmp_path / "v"), "--quiet", "--no-realtime"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    summary = json.loads((tmp_path / "v" / "summary.json").read_text())
    assert summary["ok"] and summary["controller"]["cycles"] >= 1000


@pytest.mark.parametrize("mode", [["--lockstep", "--no-realtime"], []], ids=["lockstep",
                                                                            "realtime"])
def test_cia402_run_on_vcan0(vcan0, tmp_path, mode) -> None:
    r = subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "run", "--profile", "cia402",
                        "-i", "socketcan", "-c", vcan0, "--duration", "1", "--out",
                        str(tmp_path / "c"), "--quiet", *mode],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    summary = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert summary["ok"] and summary["profile"] == "cia402"
    assert summary["controller"]["frames"]["encoder_accepted"] >= 1000
    assert summary["tracking"]["percent_tracking_error"] < 5.0
