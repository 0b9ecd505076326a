"""Kill and restart each node of a running real-time pair; report what the bus showed.

Run inside an isolated namespace (the test does): prints one JSON object.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from typing import Any

from uwarm_common.bus import open_bus
from uwarm_common.codec import Receiver, Status, load_codec
from uwarm_common.protocol import OpCommand, State
from uwarm_hil.operator import OperatorLink

PY = sys.executable
BUS = ["-i", "udp_multicast"]


class Watch:
    def __init__(self) -> None:
        self.codec = load_codec()
        self.bus = open_bus(interface="udp_multicast")
        self.op = OperatorLink(self.bus, self.codec)
        self.status = Receiver(self.codec["CONTROLLER_STATUS"], None)
        self.enc = Receiver(self.codec["ENCODER_FEEDBACK"], None)
        self.torque = Receiver(self.codec["TORQUE_COMMAND"], None)
        self.state = None
        self.fault = None
        self.watchdog = None
        self.encoder_frames = 0
        self.last_torque: dict[str, float] = {}

    def pump(self, seconds: float) -> None:
        end = time.time() + seconds
        while time.time() < end:
            m = self.bus.recv(0.01)
            if m is None:
                continue
            fid = m.arbitration_id
            c = self.codec
            if fid == c["CONTROLLER_STATUS"].frame_id:
                self.status.reset()
                if self.status.accept(m.data) == Status.OK:
                    v = self.status.values
                    self.state = State(int(v[c["CONTROLLER_STATUS"].index("CtrlStatus_State")]))
                    self.fault = int(v[c["CONTROLLER_STATUS"].index("CtrlStatus_FaultReason")])
            elif fid == c["ENCODER_FEEDBACK"].frame_id:
                self.enc.reset()
                if self.enc.accept(m.data) == Status.OK:
                    self.encoder_frames += 1
                    i = c["ENCODER_FEEDBACK"].index("Encoder_WatchdogTripped")
                    self.watchdog = (int(self.enc.values[i]), m.timestamp)
            elif fid == c["TORQUE_COMMAND"].frame_id:
                self.torque.reset()
                if self.torque.accept(m.data) == Status.OK:
                    tq = c["TORQUE_COMMAND"]
                    self.last_torque = {n: self.torque.values[tq.index(n)] for n in
                                        ("TorqueCmd_Joint1", "TorqueCmd_Joint2",
                                         "TorqueCmd_Enable")}

    def until(self, predicate: Any, timeout: float) -> float | None:
        t0 = time.time()
        while time.time() - t0 < timeout:
            self.pump(0.002)
            if predicate():
                return time.time() - t0
        return None


def controller(*extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([PY, "-m", "controller.cli", *BUS, *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def plant() -> subprocess.Popen[bytes]:
    return subprocess.Popen([PY, "-m", "plant_emulator.cli", *BUS],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main() -> None:
    w = Watch()
    out: dict[str, Any] = {}
    c = controller("--enable-on-start", "--feedback-timeout", "20")
    p = plant()
    out["activated_s"] = w.until(lambda: w.state == State.ACTIVE, 30.0)
    w.pump(1.0)
    c.send_signal(signal.SIGKILL)
    c.wait()
    # the plant's watchdog (20 ms) must trip, visible in the encoder frames
    out["plant_watchdog_after_controller_kill_s"] = w.until(
        lambda: w.watchdog is not None and w.watchdog[0] == 1, 2.0)
    c = controller("--feedback-timeout", "20")
    out["restarted_controller_ready_s"] = w.until(lambda: w.state == State.READY, 30.0)
    # this time as a user would: the operator CLI
    subprocess.run([PY, "-m", "uwarm_hil.cli", "operator", "enable", *BUS], check=True,
                   capture_output=True)
    out["enabled_after_restart_s"] = w.until(lambda: w.state == State.ACTIVE, 2.0)
    out["plant_watchdog_cleared"] = w.watchdog is not None and w.watchdog[0] == 0
    w.pump(0.5)
    p.send_signal(signal.SIGKILL)
    p.wait()
    out["controller_fault_after_plant_kill_s"] = w.until(lambda: w.state == State.FAULT, 2.0)
    out["fault_reason"] = w.fault
    w.pump(0.05)
    out["torque_after_plant_kill"] = dict(w.last_torque)
    p = plant()
    # the restarted plant is back once it has sent 100 frames (its start-up takes seconds on
    # a loaded machine: a fixed wait here sent ENABLE before any feedback existed)
    before = w.encoder_frames
    out["plant_back_after_s"] = w.until(lambda: w.encoder_frames > before + 100, 60.0)
    out["still_fault_after_plant_restart"] = w.state == State.FAULT  # latched
    w.op.send(OpCommand.ENABLE)
    out["enabled_after_plant_restart_s"] = w.until(lambda: w.state == State.ACTIVE, 2.0)
    for proc in (c, p):
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
    w.bus.shutdown()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
