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
from scenario_support import (  # noqa: E402
    Recording,
    lockstep_pair,
    operator_key_env,
    stop_processes,
    wait_until,
)

from uwarm_common.codec import Receiver, Status, load_codec  # noqa: E402
from uwarm_common.protocol import State  # noqa: E402

PY = sys.executable
BUS = ["-i", "udp_multicast"]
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
    out.mkdir(parents=True, exist_ok=True)
    _, env = operator_key_env(out)
    watch = StatusWatch()
    rec = Recording(out, watch)
    # lockstep: paced by the exchange, so a loaded machine slows the pair down instead of
    # starving one node (the commands and verdicts are the same as in real time)
    common = [*BUS, "--profile", profile, "--lockstep", "--no-realtime", "--run-dir", str(out)]
    ctrl, plant = lockstep_pair(common, env, "--heartbeat-ms", "1000")
    result: dict[str, Any] = {"profile": profile, "steps": []}
    try:
        result["ready"] = wait_until(lambda: watch.state == State.READY, 60)
        for step in STEPS:
            t0 = time.time()  # the bus log's clock
            r = subprocess.run([PY, "-m", "uwarm_hil.cli", "operator", step, *BUS, "--timeout",
                                "3"], env=env, capture_output=True, text=True, timeout=300)
            result["steps"].append({"command": step, "rc": r.returncode, "t": [t0, time.time()],
                                    "lines": (r.stdout + r.stderr).strip().splitlines()})
    finally:
        stop_processes(ctrl, plant)
        rec.close()
    result["controller_stderr"] = ctrl.stderr.read()[-300:] if ctrl.stderr else ""
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
