"""``uwarm-hil run`` from outside, as a user meets it: signals, odd frames, an e-stop, a
controller that never goes ACTIVE, the bus it refuses to follow, the log formats."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from uwarm_common.codec import load_codec
from uwarm_common.netns import unshare_prefix
from uwarm_common.observer import StreamObserver

from .host_gate import needs_realtime, on_a_realtime_host

PY = sys.executable
RUN = [PY, "-m", "uwarm_hil.cli", "run"]

pytestmark = pytest.mark.netns


@pytest.fixture(autouse=True)
def _needs_namespace() -> None:
    if unshare_prefix() is None:
        pytest.skip("cannot create an isolated network namespace")


def wait_for_text(path: Path, text: str, proc: subprocess.Popen[bytes], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        time.sleep(0.05)
    return False


def processes_mentioning(text: str) -> list[str]:
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if text in cmd:
            found.append(f"{pid}: {cmd}")
    return found


def last_torque_frame(log: Path) -> tuple[float, float, float]:
    """The last TORQUE_COMMAND in the log, decoded as a passive node would (the torque stream
    is freshness-bound: synchronised on the controller's challenge frames)."""
    obs = StreamObserver(load_codec())
    last = None
    with can.LogReader(str(log)) as reader:
        for msg in reader:
            if obs.accept(msg) == "torque":
                tq = obs.torque
                last = (tq.tau1, tq.tau2, 1.0 if tq.enable else 0.0)
    assert last is not None, "no torque frame logged"
    return last


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_the_run_in_order(tmp_path, sig, code) -> None:
    on_a_realtime_host(lambda out: _signal_stops(out, sig, code), tmp_path)


def _signal_stops(out: Path, sig: signal.Signals, code: int) -> None:
    err = out.parent / "stderr.txt"
    with err.open("w") as fh:
        proc = subprocess.Popen([*RUN, "--duration", "120", "--out", str(out)],
                                stdout=subprocess.DEVNULL, stderr=fh)
    try:
        # the signal is meant for a pair that runs: one the host stopped first ended itself
        needs_realtime(wait_for_text(err, "ACTIVE", proc, 90), err.read_text())
        proc.send_signal(sig)
        assert proc.wait(timeout=90) == code, err.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] is False
    assert summary["problems"][0] == f"stopped by {sig.name}"
    assert "Traceback" not in err.read_text()
    tau1, tau2, enable = last_torque_frame(out / "bus.log")
    assert (tau1, tau2, enable) == (0.0, 0.0, 0.0)  # drives off, and it is in the log
    assert summary["bus_log"]["complete"] and summary["bus_log"]["lost"] == 0
    assert processes_mentioning(str(out)) == []  # nothing left running
    # the prompt back, not plots: `uwarm-hil report` makes them (issue 26: 40 s under load)
    assert not (out / "report.html").exists() and not list(out.glob("*.png"))


def test_odd_frames_do_not_stop_the_run_and_an_estop_ends_it(isolated, tmp_path) -> None:
    on_a_realtime_host(lambda _: _odd_frames(isolated), tmp_path)


def _odd_frames(isolated) -> None:
    r = isolated([PY, str(Path(__file__).with_name("scenario_run_odd_frames.py"))],
                 timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    # still running after the odd frames: a run the host stopped meanwhile (exit 3) is not
    # the frames' doing only with its evidence (host_gate); any other end fails
    needs_realtime(res["running_after_odd"], f"the run ended during the odd frames: "
                                             f"{res['stderr'][-300:]}")
    # ACTIVE before and after the odd frames (30 status frames): a pair the host stopped
    # meanwhile is not the frames' doing only with its evidence (host_gate)
    needs_realtime(res["active_frames"] == 5 and res["active_after_odd"] == 30,
                   f"ACTIVE status frames {res['active_frames']}, after {res['active_after_odd']}")
    s = res["summary"]
    assert res["rc"] == 1, res["stderr"]
    assert res["seconds_to_end"] < 60  # not the 120 s of --duration
    assert s["ok"] is False and "controller went ESTOP during the run" in s["problems"]
    assert s["bus_log"]["monitor_errors"] == 0
    assert s["bus_log"]["undecodable"] == 1  # the datagram that is no CAN frame, counted
    assert "Traceback" not in res["stderr"]


def test_a_controller_that_never_goes_active_ends_at_the_startup_timeout(tmp_path) -> None:
    plant = tmp_path / "deaf_plant.toml"
    plant.write_text("[faults.bus]\ndrop_rate = 1.0\n")  # the plant answers nothing
    out = tmp_path / "run"
    t0 = time.monotonic()
    r = subprocess.run([*RUN, "--duration", "5", "--startup-timeout", "8", "--plant-config",
                        str(plant), "--out", str(out), "--quiet"], capture_output=True,
                       text=True, timeout=180)
    assert r.returncode == 1, r.stderr
    assert time.monotonic() - t0 < 120
    s = json.loads((out / "summary.json").read_text())
    assert s["ok"] is False
    assert any("not ACTIVE within 8 s" in p for p in s["problems"]), s["problems"]


def test_demo_ignores_canrc_and_can_env_and_writes_asc_with_rotation(tmp_path) -> None:
    home = tmp_path / "home"
    home.mkdir()
    (home / ".canrc").write_text("[default]\ninterface = socketcan\nchannel = can0\n")
    env = {**os.environ, "HOME": str(home), "CAN_INTERFACE": "socketcan", "CAN_CHANNEL": "can0"}
    out = tmp_path / "run"
    # lockstep: what is tested is the bus chosen and the log written, not real time (a
    # real-time run here ended exit 3 on a loaded CI host)
    r = subprocess.run([*RUN, "--lockstep", "--duration", "1.5", "--out", str(out), "--quiet",
                        "--log-format", "asc", "--log-max-bytes", "65536"],
                       capture_output=True, text=True, timeout=180, env=env)
    assert r.returncode == 0, r.stderr
    notes = [line for line in r.stderr.splitlines() if line.startswith("note: ignoring")]
    assert len(notes) == 1 and "socketcan can0" in notes[0]
    s = json.loads((out / "summary.json").read_text())
    assert s["ok"] and s["bus"]["interface"] == "udp_multicast"
    logs = sorted(out.glob("bus*.asc"))
    assert len(logs) >= 2  # rotated by size (> 2000 frames of ~65 B: >= 130 kB)
    frames = 0
    for log in logs:
        with can.LogReader(str(log)) as reader:
            frames += sum(1 for _ in reader)
    assert frames == s["bus_log"]["frames_logged"] > 2000


def test_a_full_disk_is_a_clean_stop_with_its_reason(tmp_path) -> None:
    """A 1 MB tmpfs as the run folder: the nodes' logs cannot grow, each node stops cleanly
    (zero torque first, no SIGBUS), and the summary names the full disk."""
    if shutil.which("unshare") is None:
        pytest.skip("needs unshare")
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["unshare", "--mount", "sh", "-c",
                        f"mount -t tmpfs -o size=1m none {mnt} && "
                        f"{' '.join(RUN)} --lockstep --duration 60 --out {mnt}/run --quiet; "
                        f"echo rc=$?; cat {mnt}/run/summary.json"],
                       capture_output=True, text=True, timeout=300)
    if "mount" in r.stderr and "rc=" not in r.stdout:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    assert "rc=1" in r.stdout, r.stdout + r.stderr  # not 135 (SIGBUS), not 0
    summary = json.loads(r.stdout.split("rc=1", 1)[1])
    assert summary["ok"] is False
    assert any("disk full" in p for p in summary["problems"]), summary["problems"]
    assert "Traceback" not in r.stderr
