"""A real-time pair under a random-frame storm from a third process (run in isolation).

The storm starts once both nodes are up and 500 torque frames were seen on the bus,
and the pair is stopped once both nodes have published a status after the storm's last
frame: conditions, not fixed times.
"""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from frame_match import unsent_frames_applied  # noqa: E402
from scenario_support import pump_until  # noqa: E402

from uwarm_common.bus import open_bus  # noqa: E402
from uwarm_common.codec import Receiver, Status, load_codec  # noqa: E402
from uwarm_common.protocol import State  # noqa: E402
from uwarm_hil.commands.inject import frames as storm_frames  # noqa: E402

PY = sys.executable
BUS = ["-i", "udp_multicast"]
PATIENCE_S = 120.0
TORQUE_FRAMES_BEFORE_STORM = 500
STORM_SEED = 1  # the injector's default: its frames can be regenerated here

# how each node treats an ID: the classes only the storm sends on (exactly countable)
NODE_IDS = {
    "controller": {"own_status": ("CONTROLLER_STATUS", "CONTROLLER_SURFACE",
                                  "CONTROLLER_TRACKING", "CONTROLLER_CHALLENGE",
                                  "CONTROLLER_VERDICT"),
                   "own_stream": ("TORQUE_COMMAND",),
                   "checked": ("ENCODER_FEEDBACK", "OPERATOR_COMMAND", "PLANT_CHALLENGE",
                               "PLANT_STATUS", "PLANT_VERDICT")},
    "plant": {"own_status": ("PLANT_STATUS", "PLANT_CHALLENGE", "PLANT_VERDICT"),
              "own_stream": ("ENCODER_FEEDBACK",),
              "checked": ("TORQUE_COMMAND", "OPERATOR_COMMAND", "CONTROLLER_CHALLENGE",
                          "CONTROLLER_STATUS", "CONTROLLER_SURFACE", "CONTROLLER_TRACKING",
                          "CONTROLLER_VERDICT")},
}


def storm_by_class(sent: int) -> dict[str, dict[str, int]]:
    """The injector's frames again (same seed), counted per node by how it treats their ID:
    on its own status/challenge IDs (NOT_OURS), its own cyclic ID (FOREIGN_SENDER), IDs it
    checks (E2E), and IDs it does not know (UNKNOWN_ID)."""
    codec = load_codec()
    gen = storm_frames("random", 0x050, random.Random(STORM_SEED))
    ids = [next(gen).arbitration_id for _ in range(sent)]
    out = {}
    for role, classes in NODE_IDS.items():
        named = {cls: {codec[n].frame_id for n in names} for cls, names in classes.items()}
        counts = {cls: sum(1 for i in ids if i in fids) for cls, fids in named.items()}
        known = set().union(*named.values())
        counts["unknown"] = sum(1 for i in ids if i not in known)
        out[role] = counts
    return out


class Watch:
    """Counts the controller's torque frames and status frames of both nodes, and reads the
    controller's state (a passive node: no counter history)."""

    def __init__(self) -> None:
        c = load_codec()
        self.bus = open_bus(interface="udp_multicast")
        self.rx_status = Receiver(c["CONTROLLER_STATUS"], None)
        self.i_state = c["CONTROLLER_STATUS"].index("CtrlStatus_State")
        self.torque_id = c["TORQUE_COMMAND"].frame_id
        self.plant_status_id = c["PLANT_STATUS"].frame_id
        self.state: State | None = None
        self.states_seen: set[State] = set()  # a drain may hold ACTIVE and a later state
        self.torque_frames = 0
        self.status_seen = {self.rx_status.codec.frame_id: 0, self.plant_status_id: 0}

    def pump(self, timeout: float = 0.01) -> None:
        m = self.bus.recv(timeout)
        while m is not None:
            fid = m.arbitration_id
            if fid == self.torque_id:
                self.torque_frames += 1
            elif fid in self.status_seen:
                self.status_seen[fid] += 1
                if fid == self.rx_status.codec.frame_id:
                    self.rx_status.reset()
                    if self.rx_status.accept(m.data) == Status.OK:
                        self.state = State(int(self.rx_status.values[self.i_state]))
                        self.states_seen.add(self.state)
            m = self.bus.recv(0.0)

    def until(self, predicate: Callable[[], bool], what: str) -> None:
        pump_until(self.pump, predicate, what, PATIENCE_S)


def stopped_nodes(d: Path, *procs: subprocess.Popen[bytes]) -> str:
    """Stop the nodes and tell how they ended (for a failure message)."""
    for proc in procs:
        proc.send_signal(signal.SIGTERM)
    codes = [proc.wait(timeout=30) for proc in procs]
    try:
        c = json.loads((d / "controller_summary.json").read_text())
        return (f"exit codes {codes}; controller {c['final_state']} ({c['fault']}), events "
                f"{[e['event'] for e in c['events']][:6]}, frames rejected "
                f"{ {k: v for k, v in c['frames']['rejected'].items() if v} }")
    except (OSError, ValueError, KeyError) as exc:
        return f"exit codes {codes}; no controller summary ({exc})"


def main() -> None:
    d = Path(tempfile.mkdtemp())
    w = Watch()
    c = subprocess.Popen([PY, "-m", "controller.cli", *BUS, "--enable-on-start",
                          "--feedback-timeout", "50", "--run-dir", str(d)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    p = subprocess.Popen([PY, "-m", "plant_emulator.cli", *BUS, "--run-dir", str(d)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        # both nodes up and exchanging (ACTIVE, or READY/FAULT when a stall of a loaded
        # machine faulted the controller first: the storm's accounting holds in any state)
        w.until(lambda: w.status_seen[w.plant_status_id] > 0 and w.state is not None,
                "both nodes' status")
        start = w.torque_frames
        w.until(lambda: w.torque_frames - start >= TORQUE_FRAMES_BEFORE_STORM,
                "torque frames before the storm")
    except SystemExit as exc:  # say what the nodes saw, from their own summaries
        raise SystemExit(f"{exc}; states seen {sorted(s.name for s in w.states_seen)}; "
                         f"{stopped_nodes(d, c, p)}") from None
    states = set(w.states_seen)
    inj = subprocess.Popen([PY, "-m", "uwarm_hil.cli", "inject", "random", *BUS, "--rate",
                            "5000", "--count", "100000", "--duration", "600", "--seed",
                            str(STORM_SEED)],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    w.until(lambda: inj.poll() is not None, "the storm's end")
    seen = dict(w.status_seen)
    w.until(lambda: all(w.status_seen[k] >= seen[k] + 2 for k in seen),
            "both nodes' status after the storm")
    w.bus.shutdown()
    for proc in (c, p):
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    injector = json.loads(inj.stdout.read() if inj.stdout else "{}")
    print(json.dumps({"injector": injector,
                      "storm_by_class": storm_by_class(injector["sent"]),
                      "dir": str(d),
                      "controller": json.loads((d / "controller_summary.json").read_text()),
                      "plant": json.loads((d / "plant_summary.json").read_text()),
                      "torque_frames": unsent_frames_applied(d),
                      "states_before_storm": sorted(x.name for x in states)}))


if __name__ == "__main__":
    main()
