"""A 2 kHz flood of ENABLE frames with random MACs against a keyed real-time controller, from
a separate process (issue 27, finding 4).

Run inside an isolated namespace (the test does): prints one JSON object.  Both nodes have
the operator key; the controller enables on start.  Once it is ACTIVE, FLOOD_S seconds of
ENABLE frames, each E2E-valid (CRC, the next alive counter) with a random 32-bit MAC, one
every 500 us; then the pair is stopped once both nodes published a status after the last
frame.  The nodes' own summaries say what became of every frame and what the cycle cost.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import can

sys.path.insert(0, str(Path(__file__).parent))
from scenario_support import pump_until, roomy_receive_buffer, stop_processes  # noqa: E402

from uwarm_common.bus import open_bus  # noqa: E402
from uwarm_common.codec import Receiver, Status, load_codec  # noqa: E402
from uwarm_common.protocol import OpCommand, OpTarget, State  # noqa: E402
from uwarm_common.secoc import make_command  # noqa: E402
from uwarm_common.timing import now_ns, sleep_until  # noqa: E402

PY = sys.executable
BUS = ["-i", "udp_multicast"]
PATIENCE_S = 60.0
FLOOD_S = float(sys.argv[1]) if len(sys.argv) > 1 else 3.0
PERIOD_NS = 500_000  # 2 kHz


class Watch:
    def __init__(self) -> None:
        c = load_codec()
        self.bus = open_bus(interface="udp_multicast")
        roomy_receive_buffer(self.bus)
        self.op = c["OPERATOR_COMMAND"]
        self.rx_status = Receiver(c["CONTROLLER_STATUS"], None)
        self.i_state = c["CONTROLLER_STATUS"].index("CtrlStatus_State")
        self.plant_status_id = c["PLANT_STATUS"].frame_id
        self.state: State | None = None
        self.status_seen = {self.rx_status.codec.frame_id: 0, self.plant_status_id: 0}

    def pump(self, timeout: float = 0.01) -> None:
        m = self.bus.recv(timeout)
        while m is not None:
            fid = m.arbitration_id
            if fid in self.status_seen:
                self.status_seen[fid] += 1
                if fid == self.rx_status.codec.frame_id:
                    self.rx_status.reset()
                    if self.rx_status.accept(m.data) == Status.OK:
                        self.state = State(int(self.rx_status.values[self.i_state]))
            m = self.bus.recv(0.0)

    def until(self, predicate: Any, what: str) -> None:
        pump_until(self.pump, predicate, what, PATIENCE_S)


def main() -> None:
    d = Path(tempfile.mkdtemp(prefix="uwarm-macflood-"))
    key = d / "operator.key"
    key.write_bytes(os.urandom(16))
    key.chmod(0o600)
    env = os.environ | {"UWARM_KEY_FILE": str(key)}
    w = Watch()
    nodes = [subprocess.Popen([PY, "-m", module, *BUS, "--run-dir", str(d), *extra],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
             for module, extra in (("controller.cli", ("--enable-on-start",
                                                       "--feedback-timeout", "50")),
                                   ("plant_emulator.cli", ()))]
    sent = 0
    try:
        w.until(lambda: w.state == State.ACTIVE and w.status_seen[w.plant_status_id] > 0,
                "ACTIVE")
        state_before = w.state
        n = round(FLOOD_S * 1e9 / PERIOD_NS)
        modulus = w.op.counter_modulus
        start = now_ns()
        for i in range(n):
            data = make_command(w.op, i % modulus, OpCommand.ENABLE, 0, OpTarget.CONTROLLER,
                                nonce=int.from_bytes(os.urandom(4), "little"),
                                key=os.urandom(16))  # a random MAC, a valid CRC
            w.bus.send(can.Message(arbitration_id=w.op.frame_id, data=data,
                                   is_extended_id=False))
            sent += 1
            if i % 64 == 0:
                w.pump(0.0)  # keep our own socket drained
            sleep_until(start + (i + 1) * PERIOD_NS)
        seconds = (now_ns() - start) / 1e9
        seen = dict(w.status_seen)
        w.until(lambda: all(w.status_seen[k] >= seen[k] + 2 for k in seen),
                "both nodes' status after the flood")
        state_after = w.state
    finally:
        w.bus.shutdown()
        stop_processes(*nodes)
    c = json.loads((d / "controller_summary.json").read_text())
    p = json.loads((d / "plant_summary.json").read_text())
    print(json.dumps({
        "sent": sent, "seconds": seconds,
        "state_before": state_before.name if state_before else None,
        "state_after": state_after.name if state_after else None,
        "exit_codes": [n.returncode for n in nodes],
        "controller": {k: c[k] for k in ("final_state", "fault", "refusals", "cycles",
                                         "overruns_missed_cycles", "timing_us")}
        | {"frames": c["frames"], "events": c["events"][:5]},
        "plant": {k: p.get(k) for k in ("rejected", "operator_accepted", "operator_refusals")},
        "dir": str(d)}))


if __name__ == "__main__":
    main()
