"""ESTOP behind a full operator queue, from a separate process (issue 27, finding 1).

Run inside an isolated namespace (the test does): prints one JSON object.  An unkeyed
real-time pair; per trial, once the controller is ACTIVE: a burst of BURST valid non-stop
operator commands (ENABLE, RESET, SELECT_LAW, START_TRAJECTORY, each E2E-valid) and an
ESTOP right behind them, in one go.  Then, from the bus: when the ESTOP arrived (its kernel
receive time on this socket, the same loopback the nodes read), how many torque frames with
enable on the controller still sent after that, when the first frame with enable off came,
and whether the controller's status said ESTOP.  RESET and ENABLE bring it back for the next
trial.  Every wait is for a state seen on the bus, never a fixed time.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import can

sys.path.insert(0, str(Path(__file__).parent))
from scenario_support import (  # noqa: E402
    host_exit,
    pump_until,
    roomy_receive_buffer,
    stop_processes,
)

from uwarm_common.bus import open_bus  # noqa: E402
from uwarm_common.codec import Receiver, Status, load_codec  # noqa: E402
from uwarm_common.observer import StreamObserver  # noqa: E402
from uwarm_common.protocol import OpCommand, OpTarget, State  # noqa: E402
from uwarm_common.secoc import make_command  # noqa: E402

PY = sys.executable
BUS = ["-i", "udp_multicast"]
PATIENCE_S = 60.0
TRIALS = int(sys.argv[1]) if len(sys.argv) > 1 else 100
BURST = 50
# a trial fails if the controller sent this many enabled torque frames after the ESTOP
GIVE_UP_FRAMES = 50
FLOOD = (OpCommand.ENABLE, OpCommand.RESET, OpCommand.SELECT_LAW, OpCommand.START_TRAJECTORY)


class Operator:
    """A third node: reads the controller's status and torque stream, sends commands."""

    def __init__(self) -> None:
        self.codec = load_codec()
        self.bus = open_bus(interface="udp_multicast")
        roomy_receive_buffer(self.bus)
        self.op = self.codec["OPERATOR_COMMAND"]
        self.streams = StreamObserver(self.codec)
        self.rx_status = Receiver(self.codec["CONTROLLER_STATUS"], None)
        self.i_state = self.codec["CONTROLLER_STATUS"].index("CtrlStatus_State")
        self.counter = 0
        self.sent = 0
        self.state: State | None = None
        self.status_seen = 0
        self.estop: bytes | None = None  # the ESTOP frame of the trial under way
        self.estop_at = 0.0  # its receive time here (0: not seen yet)
        self.enabled_after = 0  # enabled torque frames after it
        self.disabled_at = 0.0  # the first torque frame with enable off after it
        self.estop_status = False  # a status frame said ESTOP after it

    def command(self, command: OpCommand, law: int = 0) -> bytes:
        data = make_command(self.op, self.counter, command, law, OpTarget.CONTROLLER)
        self.counter = (self.counter + 1) % self.op.counter_modulus
        self.bus.send(can.Message(arbitration_id=self.op.frame_id, data=data,
                                  is_extended_id=False))
        self.sent += 1
        return data

    def pump(self, timeout: float = 0.01) -> None:
        m = self.bus.recv(timeout)
        while m is not None:
            self._seen(m)
            m = self.bus.recv(0.0)

    def _seen(self, m: can.Message) -> None:
        fid = m.arbitration_id
        if fid == self.op.frame_id and self.estop is not None and not self.estop_at \
                and bytes(m.data) == self.estop:
            self.estop_at = m.timestamp  # our own frame, looped back: when it arrived
        elif self.streams.accept(m) == "torque" and self.estop_at and \
                m.timestamp > self.estop_at and not self.disabled_at:
            if self.streams.torque.enable:
                self.enabled_after += 1
            else:
                self.disabled_at = m.timestamp
        elif fid == self.rx_status.codec.frame_id:
            self.rx_status.reset()
            if self.rx_status.accept(m.data) == Status.OK:
                self.state = State(int(self.rx_status.values[self.i_state]))
                self.status_seen += 1
                if self.estop_at and self.state == State.ESTOP:
                    self.estop_status = True

    def until(self, predicate: Any, what: str) -> None:
        pump_until(self.pump, predicate, what, PATIENCE_S)

    def make_active(self) -> int:
        """RESET (when latched) and ENABLE until the controller is ACTIVE; how many tries."""
        tries = 0
        while self.state != State.ACTIVE:
            tries += 1
            if tries > 20:  # the pair keeps faulting: a host that cannot keep real time
                host_exit(f"not ACTIVE after 20 tries (state {getattr(self.state, 'name', None)})")
            if self.state in (State.ESTOP, State.FAULT):
                self.command(OpCommand.RESET)
                seen = self.status_seen
                self.until(lambda s=seen: self.state != State.ESTOP or self.status_seen > s + 3,
                           "status after RESET")
            self.command(OpCommand.ENABLE)
            seen = self.status_seen
            self.until(lambda s=seen: self.state == State.ACTIVE or self.status_seen > s + 3,
                       "status after ENABLE")
        return tries

    def trial(self, k: int) -> dict[str, Any]:
        self.estop_at = self.disabled_at = 0.0
        self.enabled_after = 0
        self.estop_status = False
        for i in range(BURST):
            self.command(FLOOD[(i + k) % len(FLOOD)])
        self.estop = self.command(OpCommand.ESTOP)
        self.until(lambda: (self.disabled_at and self.estop_status)
                   or self.enabled_after >= GIVE_UP_FRAMES, "the ESTOP's effect")
        return {"enabled_frames_after": self.enabled_after,
                "disabled_after_us": round((self.disabled_at - self.estop_at) * 1e6)
                if self.disabled_at else None,
                "status_estop": self.estop_status}


def main() -> None:
    d = Path(tempfile.mkdtemp(prefix="uwarm-estop-"))
    op = Operator()
    ctrl = subprocess_node("controller.cli", d, "--enable-on-start", "--feedback-timeout", "50")
    plant = subprocess_node("plant_emulator.cli", d)
    trials: list[dict[str, Any]] = []
    recoveries = 0
    try:
        op.until(lambda: op.state == State.ACTIVE, "ACTIVE")
        op.until(lambda: op.streams.torque.counter >= 0, "the torque stream decoded")
        for k in range(TRIALS):
            recoveries += op.make_active()
            trials.append(op.trial(k))
        seen = op.status_seen
        op.until(lambda: op.status_seen >= seen + 2, "status after the last trial")
    finally:
        op.bus.shutdown()
        stop_processes(ctrl, plant)
    c = json.loads((d / "controller_summary.json").read_text())
    p = json.loads((d / "plant_summary.json").read_text())
    print(json.dumps({"trials": trials, "operator_frames_sent": op.sent,
                      "recoveries": recoveries,
                      "exit_codes": [ctrl.returncode, plant.returncode],
                      "controller": {k: c[k] for k in ("final_state", "fault", "refusals",
                                                       "overruns_missed_cycles", "cycles")}
                      | {"frames": c["frames"], "exec_us": c["timing_us"]["exec"]},
                      "plant": {"operator_accepted": p.get("operator_accepted"),
                                "rejected": p["rejected"]},
                      "dir": str(d)}))


def subprocess_node(module: str, d: Path, *extra: str) -> Any:
    import subprocess

    return subprocess.Popen([PY, "-m", module, *BUS, "--run-dir", str(d), *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


if __name__ == "__main__":
    main()
