"""Kill and restart each node of a running real-time pair; report what the bus showed.

Run inside an isolated namespace (the test does): prints one JSON object.  Every step waits
for a condition seen on the bus (a state, a bit, frames from a restarted node), never for a
fixed time; the timeouts are only there so a broken build fails instead of hanging.  Times
are measured between kernel receive timestamps of the frames themselves, so a watcher that
is scheduled late does not distort them.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from uwarm_common.bus import open_bus
from uwarm_common.codec import Receiver, Status, load_codec
from uwarm_common.observer import StreamObserver
from uwarm_common.protocol import OpCommand, State
from uwarm_common.runlog import PARTIAL_SUFFIX, recover_partial
from uwarm_hil.operator import OperatorLink

PY = sys.executable
BUS = ["-i", "udp_multicast"]
PATIENCE_S = 60.0  # generous: a loaded CI machine starts Python slowly


class Watch:
    """A passive node: decodes the controller's status, the plant's encoder frames and the
    controller's torque frames, remembering each one's receive time."""

    def __init__(self) -> None:
        self.codec = load_codec()
        self.bus = open_bus(interface="udp_multicast")
        self.op = OperatorLink(self.bus, self.codec)
        c = self.codec
        self.status_id = c["CONTROLLER_STATUS"].frame_id
        self.rx_status = Receiver(c["CONTROLLER_STATUS"], None)
        self.i_state, self.i_fault = c["CONTROLLER_STATUS"].indices("CtrlStatus_State",
                                                                    "CtrlStatus_FaultReason")
        self.streams = StreamObserver(c)  # the bound cyclic streams, synced on challenges
        self.fb, self.torque = self.streams.feedback, self.streams.torque
        self.state: State | None = None
        self.state_at = 0.0
        self.fault = -1
        self.fb_count = self.torque_count = 0
        self.fb_since_torque = self.torque_since_fb = 0  # frames of one node since the other's
        self.fb_at = self.torque_at = 0.0
        self.watchdog_set_at = 0.0  # first encoder frame with the watchdog bit, since reset
        self.fault_at = 0.0  # first status frame saying FAULT, since reset
        self.fb_until_watchdog = self.torque_until_fault = -1

    def mark(self) -> None:
        """Forget the 'first time seen' markers before a new step."""
        self.watchdog_set_at = self.fault_at = 0.0
        self.fb_count = self.torque_count = 0

    def pump(self, timeout: float = 0.01) -> None:
        m = self.bus.recv(timeout)
        while m is not None:
            self._handle(m)
            m = self.bus.recv(0.0)

    def _handle(self, m: Any) -> None:
        fid = m.arbitration_id
        if fid == self.status_id:
            self.rx_status.reset()  # the watcher joins streams mid-way: no counter history
            if self.rx_status.accept(m.data) == Status.OK:
                v = self.rx_status.values
                self.state, self.fault = State(int(v[self.i_state])), int(v[self.i_fault])
                self.state_at = m.timestamp
                if self.state == State.FAULT and not self.fault_at:
                    self.fault_at = m.timestamp
                    self.torque_until_fault = self.torque_since_fb
            return
        kind = self.streams.accept(m)
        if kind == "feedback":
            self.fb_count += 1
            self.fb_since_torque += 1
            self.torque_since_fb = 0
            self.fb_at = m.timestamp
            if self.fb.watchdog_tripped and not self.watchdog_set_at:
                self.watchdog_set_at = m.timestamp
                self.fb_until_watchdog = self.fb_since_torque
        elif kind == "torque":
            self.torque_count += 1
            self.torque_since_fb += 1
            self.fb_since_torque = 0
            self.torque_at = m.timestamp

    def until(self, predicate: Callable[[], bool], what: str) -> None:
        end = time.monotonic() + PATIENCE_S
        while not predicate():
            if time.monotonic() > end:
                raise SystemExit(f"timed out waiting for: {what}")
            self.pump()

    def enable(self, send: Callable[[], None]) -> int:
        """ENABLE until ACTIVE; each refusal (feedback not yet fresh) is answered on the bus
        by the next status frame, so every attempt waits for one.  Returns the attempts."""
        for attempt in range(1, 21):
            send()
            seen = self.state_at
            self.until(lambda s=seen: self.state_at > s and (
                self.state == State.ACTIVE or self.state_at > s + 0.05), "status after ENABLE")
            if self.state == State.ACTIVE:
                return attempt
        raise SystemExit("ENABLE refused 20 times")


def controller(*extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([PY, "-m", "controller.cli", *BUS, "--feedback-timeout", "20",
                             *extra], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def plant(*extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([PY, "-m", "plant_emulator.cli", *BUS, *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def stale_fault_from_log(log_dir: str) -> tuple[int, float]:
    """From the controller's own per-cycle log: cycles from the last fresh feedback to the
    first FAULT, and the feedback's age then [us]."""
    csv = Path(log_dir) / "controller_timing.csv"
    header = csv.read_text().split("\n", 1)[0].split(",")
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    state, fresh = data[:, header.index("state")], data[:, header.index("feedback_counter")]
    fault = int(np.nonzero(state == int(State.FAULT))[0][0])
    last_fresh = int(np.nonzero(fresh[:fault] >= 0)[0][-1])
    return fault - last_fresh, float(data[fault, header.index("feedback_age_us")])


def periods_until_watchdog(log_dir: str) -> int:
    """From the killed plant's own per-period log: periods between the last new torque frame
    (a new latency sample) and the watchdog trip that followed.  Plant time, so a stall of
    the shared machine (which also stops the watcher) cannot stretch it."""
    csv = recover_partial(Path(log_dir) / f"plant_trace{PARTIAL_SUFFIX}")
    assert csv is not None
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    header = csv.read_text().split("\n", 1)[0].split(",")
    wd, lat = data[:, header.index("watchdog")], data[:, header.index("latency_us")]
    live = np.nonzero(wd == 0)[0]
    trip = int(live[0] + np.nonzero(wd[live[0]:] == 1)[0][0])  # first trip after going live
    changed = np.nonzero(lat[1:trip] != lat[: trip - 1])[0]
    return trip - int(changed[-1] + 1)


def main() -> None:
    w = Watch()
    out: dict[str, Any] = {}
    c = controller("--enable-on-start")
    first_plant_log = tempfile.mkdtemp(prefix="uwarm-kill-")
    p = plant("--run-dir", first_plant_log)
    w.until(lambda: w.state == State.ACTIVE, "first activation")
    w.mark()
    w.until(lambda: w.torque_count >= 200 and w.torque.enable, "200 torque frames while ACTIVE")
    w.mark()
    c.send_signal(signal.SIGKILL)
    c.wait()
    w.until(lambda: w.watchdog_set_at > 0, "plant watchdog after the controller's death")
    # the watchdog frame comes after the dead controller's last torque frame
    out["plant_watchdog_after_controller_kill_s"] = w.watchdog_set_at - w.torque_at
    # in the plant's own time: encoder frames it sent after the last torque frame (one per
    # period it ran; a stalled machine delays them but does not add any)
    out["encoder_frames_until_watchdog"] = w.fb_until_watchdog
    second_controller_log = tempfile.mkdtemp(prefix="uwarm-kill-")
    c = controller("--run-dir", second_controller_log)
    w.until(lambda: w.state == State.READY, "restarted controller READY")
    out["restarted_controller_ready"] = True
    # this time as a user would: the operator CLI
    out["enable_attempts_after_restart"] = w.enable(lambda: subprocess.run(
        [PY, "-m", "uwarm_hil.cli", "operator", "enable", *BUS], check=True,
        capture_output=True))
    w.mark()
    w.until(lambda: w.fb_count > 0 and not w.fb.watchdog_tripped, "plant watchdog cleared")
    out["plant_watchdog_cleared"] = True
    w.until(lambda: w.torque_count >= 200 and w.torque.enable, "torque again while ACTIVE")
    w.mark()
    p.send_signal(signal.SIGKILL)
    p.wait()
    w.until(lambda: w.fault_at > 0, "controller FAULT after the plant's death")
    out["controller_fault_after_plant_kill_s"] = w.fault_at - w.fb_at
    out["torque_frames_until_fault"] = w.torque_until_fault  # controller periods
    out["fault_reason"] = w.fault
    w.mark()
    w.until(lambda: w.torque_count >= 3, "torque frames after the fault")
    out["torque_after_plant_kill"] = {"tau1": w.torque.tau1, "tau2": w.torque.tau2,
                                      "enable": w.torque.enable}
    p = plant()
    w.mark()
    # the new plant is live and the controller answers its frames: the fault must hold
    w.until(lambda: w.fb_count >= 100 and w.torque_count >= 100, "restarted plant's frames")
    w.until(lambda: w.state_at > w.fb_at, "a status frame after the new feedback")
    out["still_fault_after_plant_restart"] = w.state == State.FAULT  # latched
    out["enable_attempts_after_plant_restart"] = w.enable(lambda: w.op.send(OpCommand.ENABLE))
    for proc in (c, p):
        proc.send_signal(signal.SIGTERM)
    out["exit_codes"] = [proc.wait(timeout=PATIENCE_S) for proc in (c, p)]
    out["plant_periods_until_watchdog"] = periods_until_watchdog(first_plant_log)
    cycles, age = stale_fault_from_log(second_controller_log)
    out["controller_cycles_until_fault"], out["feedback_age_at_fault_us"] = cycles, age
    w.bus.shutdown()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
