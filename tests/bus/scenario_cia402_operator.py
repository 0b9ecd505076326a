"""Operator commands against a real-time CiA 402 pair: ENABLE, ESTOP, RESET, ENABLE.

Run inside an isolated namespace (the test does): prints one JSON object with what the bus
showed after each command (drive 1's controlwords and statusword states).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from uwarm_common.bus import open_bus
from uwarm_common.cia402 import state_of
from uwarm_common.codec import Receiver, Status, load_codec
from uwarm_common.protocol import OpCommand, State
from uwarm_hil.bus.operator import OperatorLink

sys.path.insert(0, str(Path(__file__).parent))
from scenario_support import roomy_receive_buffer, stop_processes  # noqa: E402

PY = sys.executable
COMMON = ["-i", "udp_multicast", "--profile", "cia402", "--no-realtime"]


class Watch:
    def __init__(self, bus: Any) -> None:
        self.bus = bus
        codec = load_codec()
        self.status = Receiver(codec["CONTROLLER_STATUS"], 14)
        self.i_state = codec["CONTROLLER_STATUS"].index("CtrlStatus_State")
        self.state = State.INIT

    def __call__(self, until: Any, seconds: float) -> dict[str, Any]:
        return watch(self, until, seconds)

    def controller(self, state: State, seconds: float) -> bool:
        """Wait until the controller reports ``state`` in its status frame."""
        end = time.monotonic() + seconds
        while time.monotonic() < end and self.state != state:
            m = self.bus.recv(0.01)
            if m is not None:
                self.see(m)
        return self.state == state

    def see(self, m: Any) -> None:
        if m.arbitration_id == self.status.codec.frame_id:
            self.status.reset()
            if self.status.accept(m.data) == Status.OK:
                self.state = State(int(self.status.values[self.i_state]))


def watch(w: Watch, until: Any, seconds: float) -> dict[str, Any]:
    """Drive 1's controlwords (in order, repeats dropped) and states until ``until`` holds."""
    cws: list[int] = []
    states: list[str] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end and not until(cws, states):
        m = w.bus.recv(0.01)
        if m is None:
            continue
        w.see(m)
        if m.arbitration_id == 0x201:
            cw = int.from_bytes(m.data[:2], "little")
            if not cws or cws[-1] != cw:
                cws.append(cw)
        elif m.arbitration_id == 0x181:
            st = state_of(int.from_bytes(m.data[:2], "little"))
            name = st.name if st is not None else "?"
            if not states or states[-1] != name:
                states.append(name)
    return {"controlwords": cws, "states": states, "done": until(cws, states)}


def main() -> int:
    bus = open_bus(interface="udp_multicast")
    roomy_receive_buffer(bus)
    op = OperatorLink(bus, load_codec())
    w = Watch(bus)
    # timeouts wider than this machine's stalls: the test is about the commands.  The
    # controller's summary goes under $TMPDIR (the host gate's folder: its missed cycles)
    run = Path(tempfile.mkdtemp(prefix="cia402-operator-"))
    ctrl = subprocess.Popen([PY, "-m", "controller.cli", *COMMON, "--feedback-timeout", "1000",
                             "--heartbeat-ms", "200", "--out", str(run)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    plant = subprocess.Popen([PY, "-m", "plant_emulator.cli", *COMMON, "--watchdog-ms", "1000"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out: dict[str, Any] = {}
    try:
        out["ready"] = w(lambda c, s: "SWITCHED_ON" in s, 60)
        out["ready"]["controller_ready"] = w.controller(State.READY, 30)
        op.send(OpCommand.ENABLE)
        out["enable"] = w(lambda c, s: "OPERATION_ENABLED" in s, 10)
        op.send(OpCommand.ESTOP)
        out["estop"] = w(lambda c, s: "SWITCH_ON_DISABLED" in s and 0 in c, 10)
        op.send(OpCommand.ENABLE)  # refused in ESTOP: nothing may move
        out["enable_in_estop"] = w(lambda c, s: False, 0.3)
        op.send(OpCommand.RESET)
        out["reset_ready"] = w.controller(State.READY, 10)
        op.send(OpCommand.ENABLE)
        out["reenable"] = w(lambda c, s: "OPERATION_ENABLED" in s, 10)
    finally:
        stop_processes(ctrl, plant)
        bus.shutdown()
    out["controller_stderr"] = ctrl.stderr.read()[-500:] if ctrl.stderr else ""
    summary = run / "controller_summary.json"
    out["controller_fault"] = json.loads(summary.read_text()).get("fault") \
        if summary.exists() else None
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
