"""A CiA 402 pair (controller as master, plant as two drives) with a bus logger.

Run inside an isolated namespace (the tests do):
``scenario_cia402.py OUT CTRL_S PLANT_S [--lockstep] [plant flags] [--ctrl controller flags]``.
The controller stops itself after CTRL_S seconds of cycles, then the plant is stopped;
prints one JSON object with both exit codes.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).parent))
from scenario_support import roomy_receive_buffer, stop_processes  # noqa: E402

from uwarm_common.bus import open_bus  # noqa: E402

PY = sys.executable
BUS = ["-i", "udp_multicast"]


class FirstStatus(can.Listener):
    """Sees the controller's first status frame (it is up: start the plant, as the
    launcher does)."""

    def __init__(self) -> None:
        self.seen = False

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == 0x200:
            self.seen = True


def main() -> int:
    out, ctrl_s, plant_s = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    extra = sys.argv[4:]
    ctrl_extra = extra[extra.index("--ctrl") + 1:] if "--ctrl" in extra else []
    extra = extra[:extra.index("--ctrl")] if "--ctrl" in extra else extra
    lockstep = ["--lockstep"] if "--lockstep" in extra else []
    plant_extra = [a for a in extra if a != "--lockstep"]
    out.mkdir(parents=True, exist_ok=True)
    bus = open_bus(interface="udp_multicast")
    roomy_receive_buffer(bus)
    writer = can.Logger(str(out / "bus.log"))
    first = FirstStatus()
    notifier = can.Notifier(bus, [writer, first], timeout=0.05)
    common = [*BUS, "--profile", "cia402", "--no-realtime", "--run-dir", str(out), *lockstep]
    with open(out / "controller.log", "w") as clog, open(out / "plant.log", "w") as plog:
        ctrl = subprocess.Popen([PY, "-m", "controller.cli", *common, "--enable-on-start",
                                 "--feedback-timeout", "50", "--duration", ctrl_s,
                                 *ctrl_extra],
                                stdout=clog, stderr=subprocess.STDOUT)
        end = time.monotonic() + 60
        while not first.seen and ctrl.poll() is None and time.monotonic() < end:
            time.sleep(0.02)
        plant = subprocess.Popen([PY, "-m", "plant_emulator.cli", *common, "--duration",
                                  plant_s, "--watchdog-ms", "50", *plant_extra],
                                 stdout=plog, stderr=subprocess.STDOUT)
        try:
            ctrl_rc = ctrl.wait(timeout=180)
        finally:
            stop_processes(ctrl, plant)
            notifier.stop()
            writer.stop()
            bus.shutdown()
    print(json.dumps({"controller_rc": ctrl_rc, "plant_rc": plant.returncode}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
