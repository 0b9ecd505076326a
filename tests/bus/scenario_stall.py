"""Freeze one node of a running real-time pair (SIGSTOP/SIGCONT from outside) and report
what the nodes did: the three situations of issue 21.

- ``frozen_controller``: the controller stops for 210 ms while the plant runs on, longer
  than its stall limit (100 ms): on resume it faults OVERRUN, never kicks.
- ``frozen_controller_short``: 60 ms, under the stall limit but over the plant's 20 ms
  watchdog, which trips: on resume the controller faults PLANT_WATCHDOG, never kicks.
- ``silent_plant``: the plant stops for 150 ms while the controller runs: FEEDBACK_STALE,
  zero torque; the plant says on resume that it did not simulate that time.
- ``half_speed_plant``: the plant runs 5 ms, stops 5 ms, for a second (feedback timeout
  20 periods, so the gaps alone do not stale): the controller must stop (PLANT_LAGGING or
  FEEDBACK_STALE), never track a plant that runs slow with a saturated torque.

Run inside an isolated namespace (the test does); prints one JSON object.  Every wait is
for a condition on the bus (a state, frames) with a timeout only so a broken build fails;
the freeze itself is the stimulus and is timed.  The verdicts are read afterwards from the
nodes' own logs (their summaries, the plant's per-period trace of applied torque).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from scenario_kill import PY, Watch  # noqa: E402  (a sibling script, not a package)
from scenario_support import host_exit  # noqa: E402

from uwarm_common.protocol import FaultReason, State  # noqa: E402

BUS = ["-i", "udp_multicast"]
ACTIVE_FRAMES = 1500  # torque frames in ACTIVE before the freeze (the normal running)
RESTARTS = 1  # a fault before the freeze restarts the pair once; then it is the host's


def _start(run: Path, controller_extra: list[str]) -> tuple[subprocess.Popen[bytes], ...]:
    run.mkdir(exist_ok=True)
    ctrl = subprocess.Popen([PY, "-m", "controller.cli", *BUS, "--enable-on-start", "--run-dir",
                             str(run / "c"), *controller_extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    plant = subprocess.Popen([PY, "-m", "plant_emulator.cli", *BUS, "--run-dir",
                              str(run / "p")],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return ctrl, plant


def _stop(*procs: subprocess.Popen[bytes]) -> list[int]:
    for p in procs:
        p.send_signal(signal.SIGCONT)
        p.send_signal(signal.SIGTERM)
    return [p.wait(timeout=60) for p in procs]


def _torque_steps(run: Path) -> dict[str, float]:
    """From the plant's own log of the torque it applied each period: the largest rise of
    |tau| in normal running (the first ACTIVE_FRAMES/2 enabled periods) and after it."""
    trace = run / "p" / "plant_trace.csv"
    header = trace.read_text().split("\n", 1)[0].split(",")
    d = np.loadtxt(trace, delimiter=",", skiprows=1, ndmin=2)
    tau = np.abs(d[:, [header.index("tau1"), header.index("tau2")]])
    on = np.nonzero(d[:, header.index("enable")] > 0.5)[0]
    rise = np.max(np.diff(tau, axis=0), axis=1)
    split = on[0] + ACTIVE_FRAMES // 2 if on.size else len(rise)
    normal = float(rise[on[0] + 50:split].max()) if on.size else 0.0  # past the start
    after = float(rise[split:].max()) if split < len(rise) else 0.0
    # total variation per second in normal running (the run's chattering measure, N m/s)
    steps = np.abs(np.diff(d[on[0] + 50:split, [header.index("tau1"), header.index("tau2")]],
                           axis=0)).sum() if on.size else 0.0
    tv = float(steps) / max(1e-9, (split - on[0] - 50) * 1e-3)
    return {"normal_max_rise": normal, "later_max_rise": after, "normal_tv_nm_per_s": tv,
            "max_abs_tau": float(tau[on[0]:].max()) if on.size else 0.0}


def _summaries(run: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    return (json.loads((run / "c" / "controller_summary.json").read_text()),
            json.loads((run / "p" / "plant_summary.json").read_text()))


def situation(name: str, w: Watch, base: Path) -> dict[str, Any]:
    # 20 periods: this shared VM stalls a node for a few ms now and then, which is not what
    # is tested here (a fault before the freeze restarts the pair, counted; each try keeps
    # its own folder, so its summaries are the host gate's evidence)
    restarts = 0
    while True:
        run = base / f"{name}-{restarts}"
        ctrl, plant = _start(run, ["--feedback-timeout", "20"])
        w.history.clear()
        w.until(lambda: w.state == State.ACTIVE, f"{name}: ACTIVE")
        w.mark()
        w.until(lambda: w.torque_count >= ACTIVE_FRAMES or w.state != State.ACTIVE,
                f"{name}: {ACTIVE_FRAMES} torque frames in ACTIVE")
        before = w.state
        if before == State.ACTIVE:
            break
        _stop(ctrl, plant)
        if restarts == RESTARTS:
            host_exit(f"{name}: the pair left ACTIVE before the freeze "
                      f"({FaultReason(w.fault).name}) in {restarts + 1} tries")
        restarts += 1
        w.until(lambda: w.state != State.ACTIVE, "the old pair gone")
    if name.startswith("frozen_controller"):
        ctrl.send_signal(signal.SIGSTOP)
        time.sleep(0.06 if name.endswith("short") else 0.21)
        ctrl.send_signal(signal.SIGCONT)
    elif name == "silent_plant":
        plant.send_signal(signal.SIGSTOP)
        time.sleep(0.15)
        plant.send_signal(signal.SIGCONT)
    else:
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            plant.send_signal(signal.SIGSTOP)
            time.sleep(0.005)
            plant.send_signal(signal.SIGCONT)
            time.sleep(0.005)
    w.until(lambda: w.state == State.FAULT, f"{name}: FAULT after the freeze")
    fault = FaultReason(w.fault).name
    w.mark()
    w.until(lambda: w.torque_count >= 50, f"{name}: torque frames after the fault")
    zero = {"tau1": w.torque.tau1, "tau2": w.torque.tau2, "enable": w.torque.enable}
    codes = _stop(ctrl, plant)
    c, p = _summaries(run)
    return {"state_before": before.name if before else None, "restarts": restarts,
            "fault_on_bus": fault,
            "torque_after_fault": zero, "exit_codes": codes,
            "controller_fault": c["fault"], "stalls": c["stalls"],
            "plant_lagging_frames": c["plant_lagging_frames"],
            "worst_error_rad": c["motion"]["worst_error_rad"],
            "longest_saturation_ms": c["motion"]["longest_saturation_ms"],
            "plant_realtime_kept": p["realtime_kept"], "plant_watchdog_trips": p["watchdog_trips"],
            **_torque_steps(run)}


def main() -> None:
    """``scenario_stall.py FOLDER [SITUATION ...]``"""
    w = Watch()
    base = Path(sys.argv[1])
    base.mkdir(parents=True, exist_ok=True)
    only = sys.argv[2:] or ["frozen_controller", "frozen_controller_short", "silent_plant",
                            "half_speed_plant"]
    out = {name: situation(name, w, base) for name in only}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
