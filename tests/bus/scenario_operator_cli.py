"""`uwarm-hil operator` against a running pair, authenticated, in either profile.

Run inside an isolated namespace (the test does): ``scenario_operator_cli.py OUT PROFILE``.
Starts the controller (waiting in READY) and the plant with one operator key, records the
bus, then runs ``operator enable``, ``estop``, ``enable`` (refused), ``reset``, ``enable`` as
separate processes with the key.  Prints one JSON object: each command's exit code and
output lines.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can

sys.path.insert(0, str(Path(__file__).parent))
from scenario_support import BUS, keyed_scenario, stop_processes  # noqa: E402

from uwarm_common.codec import Receiver, Status, load_codec  # noqa: E402
from uwarm_common.protocol import State  # noqa: E402

PY = sys.executable
STEPS = ("enable", "estop", "enable", "reset", "enable")


class StatusWatch(can.Listener):
    def __init__(self) -> None:
        codec = load_codec()
        self.rx = Receiver(codec["CONTROLLER_STATUS"], None)
        self.i_state = codec["CONTROLLER_STATUS"].index("CtrlStatus_State")
        self.state = State.INIT

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == self.rx.codec.frame_id and self.rx.accept(msg.data) == \
                Status.OK:
            self.state = State(int(self.rx.values[self.i_state]))


def main() -> int:
    out, profile = Path(sys.argv[1]), sys.argv[2]
    env, bus = keyed_scenario(out)
    writer = can.Logger(str(out / "bus.log"))
    watch = StatusWatch()
    notifier = can.Notifier(bus, [writer, watch], timeout=0.05)
    # lockstep: paced by the exchange, so a loaded machine slows the pair down instead of
    # starving one node (the commands and verdicts are the same as in real time)
    common = [*BUS, "--profile", profile, "--lockstep", "--no-realtime", "--run-dir", str(out)]
    # limits wider than this machine's stalls: the test is about the commands
    ctrl = subprocess.Popen([PY, "-m", "controller.cli", *common, "--feedback-timeout", "1000",
                             "--heartbeat-ms", "1000"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    plant = subprocess.Popen([PY, "-m", "plant_emulator.cli", *common, "--watchdog-ms", "1000"],
                             env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    result: dict[str, Any] = {"profile": profile, "steps": []}
    try:
        end = time.monotonic() + 60
        while watch.state != State.READY and time.monotonic() < end:
            time.sleep(0.02)
        result["ready"] = watch.state == State.READY
        for step in STEPS:
            t0 = time.time()  # the bus log's clock
            r = subprocess.run([PY, "-m", "uwarm_hil.cli", "operator", step, *BUS, "--timeout",
                                "3"], env=env, capture_output=True, text=True, timeout=300)
            result["steps"].append({"command": step, "rc": r.returncode, "t": [t0, time.time()],
                                    "lines": (r.stdout + r.stderr).strip().splitlines()})
    finally:
        stop_processes(ctrl, plant)
        notifier.stop()
        writer.stop()
        bus.shutdown()
    result["controller_stderr"] = ctrl.stderr.read()[-300:] if ctrl.stderr else ""
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
