"""The drives honour the operator's ESTOP on their own: a master that ignores it.

Run inside an isolated namespace (the test does): ``scenario_cia402_estop.py OUT``.  The
plant runs as two CiA 402 drives (lockstep: one period per SYNC); this process is a CANopen
master (the controller's hardware interface, no supervisor) that keeps commanding
OPERATION_ENABLED and a torque at every SYNC (the next as soon as the drives answered),
whatever the operator says.  ``uwarm-hil operator estop`` and then ``reset`` are run as
separate processes.  Prints one JSON object: what the drives reported (states, torque
actual) in each phase.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))
from scenario_support import roomy_receive_buffer, stop_processes  # noqa: E402

from controller.cia402_hardware import Cia402ControllerHardware  # noqa: E402
from controller.contract import Sampling  # noqa: E402
from uwarm_common.bus import open_bus  # noqa: E402
from uwarm_common.cia402 import DriveState  # noqa: E402
from uwarm_common.cia402_pdo import EDS_PATH, PDO_DBC_PATH  # noqa: E402
from uwarm_common.codec import load_codec  # noqa: E402
from uwarm_common.plain_codec import load_plain_codec  # noqa: E402

PY = sys.executable
BUS = ["-i", "udp_multicast"]
TAU = (2.0, -1.0)  # N m: 100 and -50 per mille of the EDS's 20 N m


class Master:
    """Cycles the drives at about 1 kHz and records what their TPDOs say."""

    def __init__(self, hw: Cia402ControllerHardware) -> None:
        self.hw = hw
        self.states: list[list[str]] = [[], []]
        self.torque: list[tuple[int, int]] = []
        self.reports: list[tuple[str, str, int, int]] = []  # per answered SYNC
        self.controlwords: set[int] = set()  # what the master sent since the last mark

    def cycle(self) -> None:
        """RPDOs and a SYNC, then the drives' answer (lockstep: paced by the drives, so
        nothing piles up in a socket buffer on a loaded machine)."""
        hw = self.hw
        hw.operator.clear()  # operator commands: ignored, on purpose
        hw.verdict = 0
        hw.write_torque(TAU[0], TAU[1], True)
        self.controlwords.update(hw.controlword)
        end = time.monotonic() + 1.0  # a stalled plant answers late, not never
        while time.monotonic() < end:
            if hw.read_one(0.01):
                self._record()
                return

    def _record(self) -> None:
        hw = self.hw
        for j in range(2):
            s = hw.state[j]
            name = s.name if s is not None else "?"
            if not self.states[j] or self.states[j][-1] != name:
                self.states[j].append(name)
        self.torque.append((hw.torque_actual[0], hw.torque_actual[1]))
        names = [s.name if s is not None else "?" for s in hw.state]
        self.reports.append((names[0], names[1], *hw.torque_actual))

    def run_until(self, cond: Any, seconds: float, proc: subprocess.Popen[str] | None = None
                  ) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.cycle()
            if cond() and (proc is None or proc.poll() is not None):
                return True
        return False

    def mark(self) -> tuple[int, list[int]]:
        self.controlwords = set()
        return len(self.reports), [len(s) for s in self.states]

    def after_stop(self, at: int) -> dict[str, Any]:
        """From the first report (after ``at``) of a drive out of OPERATION_ENABLED: the
        states and torques the drives reported."""
        rest = self.reports[at:]
        first = next((i for i, r in enumerate(rest) if "OPERATION_ENABLED" not in r[:2]), None)
        if first is None:
            return {"reports": 0}
        tail = rest[first:]
        return {"reports": len(tail), "first": tail[0],
                "enabled_again": sum(1 for r in tail if "OPERATION_ENABLED" in r[:2]),
                "torques": sorted({(r[2], r[3]) for r in tail})}


def both(hw: Cia402ControllerHardware, state: DriveState) -> bool:
    return hw.state[0] == state and hw.state[1] == state


def operator(command: str) -> subprocess.Popen[str]:
    # three copies: a plant stalled by a loaded machine may lose one in a full socket buffer
    return subprocess.Popen([PY, "-m", "uwarm_hil.cli", "operator", command, *BUS,
                             "--timeout", "0.2", "--repeat", "3"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def main() -> int:
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    bus = open_bus(interface="udp_multicast")
    roomy_receive_buffer(bus)
    plant_log = open(out / "plant.log", "w")  # noqa: SIM115 - closed after the plant ends
    plant = subprocess.Popen([PY, "-m", "plant_emulator.cli", *BUS, "--profile", "cia402",
                              "--lockstep", "--no-realtime", "--watchdog-ms", "1000",
                              "--run-dir", str(out)],
                             stdout=plant_log, stderr=subprocess.STDOUT)
    hw = Cia402ControllerHardware(bus, load_codec(), load_plain_codec(PDO_DBC_PATH),
                                  [str(EDS_PATH)] * 2, 1_000_000, heartbeat_ms=200,
                                  heartbeat_timeout_ms=10_000, boot_timeout_s=60.0,
                                  sampling=Sampling())
    result: dict[str, Any] = {}
    m = Master(hw)
    try:
        hw.start(lambda: True)
        ok = m.run_until(lambda: both(hw, DriveState.OPERATION_ENABLED)
                         and hw.torque_actual == [100, -50], 20)
        result["enabled"] = {"done": ok, "torque": m.torque[-1] if m.torque else None}
        at, seen = m.mark()
        # windows wide enough for a CLI that takes seconds to start on a loaded machine
        proc = operator("estop")
        ok = m.run_until(lambda: both(hw, DriveState.SWITCH_ON_DISABLED), 60, proc)
        # and it stays so for 100 more SYNCs while the master asks for OPERATION_ENABLED
        stopped = len(m.reports)
        m.run_until(lambda: len(m.reports) - stopped >= 100, 30)
        result["estop"] = {"done": ok, "cli": proc.communicate()[0],
                           "states": [s[n - 1 if n else 0:] for s, n in zip(m.states, seen,
                                                                           strict=True)],
                           "controlwords": sorted(m.controlwords),
                           "after": m.after_stop(at)}
        at, seen = m.mark()
        proc = operator("reset")
        ok = m.run_until(lambda: both(hw, DriveState.OPERATION_ENABLED)
                         and hw.torque_actual == [100, -50], 60, proc)
        result["reset"] = {"done": ok, "cli": proc.communicate()[0],
                           "states": [s[n - 1 if n else 0:] for s, n in zip(m.states, seen,
                                                                           strict=True)]}
        hw.close()
    finally:
        stop_processes(plant)
        bus.shutdown()
        plant_log.close()
    result["plant_rc"] = plant.returncode
    if not (out / "plant_summary.json").exists():
        print(json.dumps(result))
        print(f"no plant summary; plant rc {plant.returncode}, its log:\n"
              f"{(out / 'plant.log').read_text()[-2000:]}", file=sys.stderr)
        return 1
    summary = json.loads((out / "plant_summary.json").read_text())
    result["plant"] = {k: summary[k] for k in ("estops", "estopped", "drive_states")}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
