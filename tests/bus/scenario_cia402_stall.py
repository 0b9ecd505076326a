"""A real-time CiA 402 pair; the plant (both drives) is SIGSTOPped for 150 ms while the
controller is ACTIVE.  Prints one JSON object: what the controller and the drives did.

Run inside an isolated namespace (the test does): ``scenario_cia402_stall.py OUT``.  Every
wait is for a condition on the bus (RPDOs enabling the drives, the controller's quick stop)
with a timeout only so a broken build fails; the freeze itself is the stimulus and is timed.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can

sys.path.insert(0, str(Path(__file__).parent))
from scenario_support import host_exit, roomy_receive_buffer, stop_processes  # noqa: E402

from uwarm_common.bus import open_bus  # noqa: E402

PY = sys.executable
BUS = ["-i", "udp_multicast"]
ENABLE_OPERATION = 0x000F  # the master's controlword while ACTIVE
ACTIVE_RPDOS = 1500  # RPDOs to drive 1 in ACTIVE before the freeze (normal running)
AFTER_FAULT = 50  # RPDOs after the controller left ACTIVE, to see what it sends then
RESTARTS = 1  # a fault before the freeze (this VM stalls now and then) restarts the pair


class Rpdos:
    """Drive 1's RPDO stream: the controlword and target torque the master sends."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.active = 0  # consecutive RPDOs with ENABLE_OPERATION
        self.since_active = -1  # RPDOs since the controlword left ENABLE_OPERATION
        self.last: tuple[int, int] = (0, 0)

    def pump(self) -> None:
        m = self.bus.recv(0.01)
        while m is not None:
            if m.arbitration_id == 0x201 and len(m.data) == 4:
                cw = int.from_bytes(m.data[0:2], "little")
                self.last = (cw, int.from_bytes(m.data[2:4], "little", signed=True))
                if cw == ENABLE_OPERATION:
                    self.active += 1
                elif self.active:
                    self.since_active += 1
            m = self.bus.recv(0.0)

    def until(self, cond: Any, what: str, patience_s: float = 120.0) -> None:
        end = time.monotonic() + patience_s
        while not cond():
            if time.monotonic() > end:
                raise SystemExit(f"scenario: timed out waiting for {what}")
            self.pump()


def _start(run: Path) -> tuple[subprocess.Popen[bytes], subprocess.Popen[bytes]]:
    run.mkdir(parents=True, exist_ok=True)
    common = [*BUS, "--profile", "cia402", "--run-dir", str(run)]
    # 20 periods: this shared VM stalls a node for a few ms now and then, which is not what
    # is tested here; the 150 ms freeze is far over it
    with open(run / "controller.log", "w") as clog, open(run / "plant.log", "w") as plog:
        ctrl = subprocess.Popen([PY, "-m", "controller.cli", *common, "--enable-on-start",
                                 "--feedback-timeout", "20"], stdout=clog,
                                stderr=subprocess.STDOUT)
        plant = subprocess.Popen([PY, "-m", "plant_emulator.cli", *common], stdout=plog,
                                 stderr=subprocess.STDOUT)
    return ctrl, plant


def main() -> int:
    out = Path(sys.argv[1])
    bus = open_bus(interface="udp_multicast")
    roomy_receive_buffer(bus)
    w = Rpdos(bus)
    restarts = 0
    try:
        while True:
            run = out / f"try{restarts}"
            ctrl, plant = _start(run)
            w.active, w.since_active = 0, -1
            w.until(lambda p=ctrl: w.active >= ACTIVE_RPDOS or w.since_active >= 0 or
                    p.poll() is not None, f"{ACTIVE_RPDOS} RPDOs in ACTIVE", 180.0)
            if w.since_active < 0 and ctrl.poll() is None:
                break
            stop_processes(ctrl, plant)
            if restarts == RESTARTS:
                host_exit(f"the pair left ACTIVE before the freeze in {restarts + 1} tries")
            restarts += 1
        plant.send_signal(signal.SIGSTOP)
        time.sleep(0.15)
        plant.send_signal(signal.SIGCONT)
        w.until(lambda: w.since_active >= AFTER_FAULT, "the controller leaving ACTIVE")
        last = w.last
        ctrl.send_signal(signal.SIGTERM)
        ctrl_rc = ctrl.wait(timeout=60)
        stop_processes(plant)
    finally:
        bus.shutdown()
    c = json.loads((run / "controller_summary.json").read_text())
    p = json.loads((run / "plant_summary.json").read_text())
    # the torque the drives applied from the freeze on (the plant's per-SYNC trace; the
    # SYNCs sent during the freeze reach it as one)
    trace = (run / "plant_trace.csv").read_text().splitlines()
    header = trace[0].split(",")
    it, i1, i2 = header.index("t"), header.index("tau1"), header.index("tau2")
    frozen_at = p["realtime_kept"]["longest"][0]["sim_t_s"] if p["realtime_kept"]["longest"] \
        else float("inf")
    rows = [r.split(",") for r in trace[1:]]
    tail = [(float(r[i1]), float(r[i2])) for r in rows if float(r[it]) > frozen_at]
    print(json.dumps({
        "restarts": restarts, "exit_codes": [ctrl_rc, plant.returncode],
        "last_rpdo": {"controlword": last[0], "target_permille": last[1]},
        "controller_fault": c["fault"], "final_state": c["final_state"],
        "worst_error_rad": c["motion"]["worst_error_rad"],
        "longest_saturation_ms": c["motion"]["longest_saturation_ms"],
        "plant_realtime_kept": p["realtime_kept"], "plant_watchdog_trips": p["watchdog_trips"],
        "drive_faults": p["drive_faults"], "drive_states": p["drive_states"],
        "emcy": c["frames"].get("emcy"), "applied_torque_at_end": tail, "run": str(run)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
