"""Forged answers to the operator's tool, from a spoofer's process on the isolated bus (issue
27 finding 3).  ``scenario_forged_verdict.py TRIES``; prints one JSON object.

A keyed controller with no plant: it refuses every ENABLE (FEEDBACK_NOT_FRESH).  Each try runs
``uwarm-hil operator enable`` (the key from $UWARM_KEY_FILE) in its own process while this
process spoofs: the moment it sees the tool's OPERATOR_COMMAND it sends, every 2 ms until the
tool exits, a CONTROLLER_CHALLENGE with a new nonce and refusal NONE, a CONTROLLER_STATUS
ACTIVE and a CONTROLLER_VERDICT about the tool's nonce (its hint byte) with state ACTIVE,
refusal NONE and a guessed MAC: what made the old tool print "ENABLE accepted ... controller:
ACTIVE".  Last, one try without the spoofer: the genuine, verified refusal.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import can

sys.path.insert(0, str(Path(__file__).parent))
from scenario_support import operator_key_file  # noqa: E402

from uwarm_common.bus import open_bus  # noqa: E402
from uwarm_common.codec import Receiver, Status, Transmitter, load_codec  # noqa: E402
from uwarm_common.protocol import Refusal, State  # noqa: E402

PY = sys.executable
BUS = ["-i", "udp_multicast"]
PATIENCE_S = 60.0


class Spoofer:
    def __init__(self) -> None:
        self.codec = c = load_codec()
        self.bus = open_bus(interface="udp_multicast")
        self.rx_ch = Receiver(c["CONTROLLER_CHALLENGE"], None)
        self.i_nonce = c["CONTROLLER_CHALLENGE"].index("CtrlChallenge_Nonce")
        self.nonce = -1  # the genuine controller's current nonce
        self.last_counter = {n: 0 for n in ("CONTROLLER_CHALLENGE", "CONTROLLER_STATUS",
                                             "CONTROLLER_VERDICT")}
        self.op_id = c["OPERATOR_COMMAND"].frame_id
        self.ids = {c[n].frame_id: n for n in self.last_counter}
        self.sent = 0

    def pump(self) -> int:
        """Read what is waiting; the nonce the operator tool's command answered (the current
        one when it came, in bus order), if one was among it, else -1."""
        command = -1
        while (m := self.bus.recv(0.0)) is not None:
            name = self.ids.get(m.arbitration_id)
            if name is not None:
                self.last_counter[name] = m.data[1] & 0x0F
                if name == "CONTROLLER_CHALLENGE":
                    self.rx_ch.reset()
                    if self.rx_ch.accept(m.data) == Status.OK:
                        self.nonce = int(self.rx_ch.values[self.i_nonce])
            if m.arbitration_id == self.op_id:
                command = self.nonce
        return command

    def _send(self, name: str, fields: dict[str, int]) -> None:
        tx = Transmitter(self.codec[name])
        for signal_name, value in fields.items():
            tx.values[tx.codec.index(signal_name)] = value
        tx.counter = (self.last_counter[name] + 1) % tx.codec.counter_modulus
        self.bus.send(can.Message(arbitration_id=tx.codec.frame_id, data=bytes(tx.pack()),
                                  is_extended_id=False))
        self.sent += 1

    def forge(self, answered: int) -> None:
        self._send("CONTROLLER_CHALLENGE", {"CtrlChallenge_Nonce": int.from_bytes(
            os.urandom(4), "little"), "CtrlChallenge_LastRefusal": Refusal.NONE})
        self._send("CONTROLLER_STATUS", {"CtrlStatus_State": State.ACTIVE})
        self._send("CONTROLLER_VERDICT", {
            "CtrlVerdict_State": State.ACTIVE, "CtrlVerdict_LastRefusal": Refusal.NONE,
            "CtrlVerdict_NonceHint": answered & 0xFF,
            "CtrlVerdict_MAC": int.from_bytes(os.urandom(4), "little")})


def tool(s: Spoofer, spoof: bool) -> dict[str, Any]:
    proc = subprocess.Popen([PY, "-m", "uwarm_hil.cli", "operator", "enable", *BUS,
                             "--timeout", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    answered, before = -1, s.sent
    end = time.monotonic() + PATIENCE_S
    while proc.poll() is None and time.monotonic() < end:
        nonce = s.pump()
        if nonce >= 0 and answered < 0:
            answered = nonce  # the nonce the tool's command answers
        if spoof and answered >= 0:
            s.forge(answered)
        time.sleep(0.002)
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    lines = (proc.stdout.read() if proc.stdout else "").strip().splitlines()
    return {"rc": proc.wait(), "lines": lines, "spoofed_frames": s.sent - before,
            "saw_command": answered >= 0}


def main() -> None:
    tries = int(sys.argv[1]) if len(sys.argv) > 1 else 6
    work = Path(tempfile.mkdtemp(prefix="uwarm-verdict-"))
    os.environ["UWARM_KEY_FILE"] = str(operator_key_file(work)[1])  # nodes and tools alike
    s = Spoofer()
    ctrl = subprocess.Popen([PY, "-m", "controller.cli", *BUS, "--run-dir", str(work / "c")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + PATIENCE_S
    while s.nonce < 0 and time.monotonic() < end:
        s.pump()  # the controller's first challenge
        time.sleep(0.01)
    runs = [tool(s, True) for _ in range(tries)]
    genuine = tool(s, False)
    ctrl.send_signal(signal.SIGTERM)
    code = ctrl.wait(timeout=PATIENCE_S)
    s.bus.shutdown()
    events = json.loads((work / "c" / "controller_summary.json").read_text())["events"]
    refused = sum(1 for e in events if e["event"].startswith("refused ENABLE"))
    print(json.dumps({"spoofed": runs, "genuine": genuine, "controller_exit": code,
                      "controller_refused_enable": refused}))


if __name__ == "__main__":
    main()
