"""The browser console against running pairs: in real Chromium (the page refused without the
token, plots that update, ENABLE with a key, ESTOP to zero torque seen on the bus, no
console errors), and `uwarm-hil run --live`."""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from .cdp import CHROMIUM

PY = sys.executable
HERE = Path(__file__).parent
SCREENSHOT = HERE.parent.parent / "docs" / "console.png"
pytestmark = pytest.mark.netns


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium (CI installs Debian's chromium)")
def test_console_in_chromium_enable_and_estop(isolated, tmp_path) -> None:
    r = isolated([PY, str(HERE / "scenario_console_browser.py"), str(tmp_path)], timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert re.fullmatch(r"live: http://127\.0\.0\.1:\d+/\?token=[\w-]{20,}", res["live_line"])
    assert res["without_token"].startswith("403 forbidden") and "token" in res["without_token"]
    assert res["key_label"].startswith("key: configured")
    assert res["enable"]["rc"] == 0, res["enable"]
    assert "ENABLE accepted by the controller" in res["enable"]["lines"]
    assert res["points"]["after"] > res["points"]["before"]  # the plots moved while ACTIVE
    assert res["estop"]["rc"] == 0 and res["estop"]["lines"][0] == "sent estop"
    latency = res["zero_torque_after_click_s"]
    assert latency is not None and latency >= 0, "no zero-torque frame after the click"
    assert res["torque_after_zero"] == []  # once zero, nothing moved the arm again
    assert res["errors"] == []
    # a lockstep pair has no 1 kHz grid: the page says so instead of a lateness (model tests)
    assert res["lateness"]["lockstep"] is True and sum(res["lateness"]["counts"]) == 0
    # the same page replays the scenario's bus.log: no panel, paused, one step, to the end
    assert re.match(r"live: http://127\.0\.0\.1:\d+/\?token=\S+ +\(replay of ",
                    res["replay_line"])
    assert res["panel_hidden"] is True
    assert 0.05 < res["stepped_s"] < 0.2  # one step: 0.1 s of the log (the page's cadence)
    end = res["replay_end"]
    assert end["done"] and end["frames"] == end["of"] and end["speed"] == 10
    assert res["replay_torque_points"] > 5 and res["replay_errors"] == []  # ~2 s at 30 Hz
    stats = res["monitor_stats"]
    assert isinstance(stats["socket_drops"], int)  # counted (SO_MEMINFO), shown on the page
    assert stats["scheduling"] == "SCHED_FIFO 50" or stats["scheduling"].startswith("normal")
    print(f"\nconsole: ESTOP click -> first zero-torque frame on the bus {latency * 1e3:.1f} ms "
          f"(lockstep pair); the page got {res['updates']} updates; monitor: "
          f"{stats['frames']} frames, {stats['socket_drops']} socket drops; phases (s from "
          f"the start): {res['phases_s']}")
    shot = tmp_path / "console.png"
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 20_000
    if os.environ.get("UWARM_UPDATE_SCREENSHOT"):
        shutil.copy(shot, SCREENSHOT)


@pytest.mark.skipif(os.geteuid() != 0, reason="the console joins the run's namespace (root)")
def test_run_live_on_the_isolated_bus(tmp_path) -> None:
    out = tmp_path / "run"
    r = subprocess.run([PY, "-m", "uwarm_hil.cli", "run", "--lockstep", "--no-realtime",
                        "--duration", "2", "--live", "--no-report", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert len(re.findall(r"^live: http://127\.0\.0\.1:\d+/\?token=\S+$", r.stderr, re.M)) == 1
    stats = json.loads((out / "console.json").read_text())
    logged = sum(1 for ln in (out / "bus.log").read_text().splitlines() if ln.startswith("("))
    assert stats["socket_drops"] == 0 and stats["recv_errors"] == 0
    assert 0.5 * logged < stats["frames"] <= logged  # it read the run's bus, outside its netns
    assert "live console: " in r.stderr


def test_run_live_port_in_use_is_refused_before_anything_starts(tmp_path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        r = subprocess.run([PY, "-m", "uwarm_hil.cli", "run", "--lockstep", "--live",
                            "--live-port", str(port), "--out", str(tmp_path / "run")],
                           capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"error: --live: 127.0.0.1:{port} is in use: give another --live-port, or 0 for a "
        "free one"]
    assert not (tmp_path / "run").exists()
