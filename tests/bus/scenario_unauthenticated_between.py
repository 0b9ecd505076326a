"""An unauthenticated command judged between an operator's reading of the nonce and its
answer (issue 26: an authenticated RESET straight after an unauthenticated one was refused
STALE_NONCE).

Run inside an isolated namespace (the test does).  Starts a keyed controller (lockstep, no
plant: it waits in INIT and publishes its challenge), then, as two tools would, on one bus:
reads the controller's nonce, sends an unauthenticated RESET (no MAC, what `uwarm-hil
operator reset` sends without a key), then the MAC'd RESET answering the nonce it read.
Prints one JSON object: the controller's verified verdict about that nonce, the nonce
after the unauthenticated frame, and the refusals in the controller's summary.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).parent))
from scenario_support import stop_processes  # noqa: E402

from uwarm_common.bus import open_bus  # noqa: E402
from uwarm_common.codec import Receiver, Status, load_codec  # noqa: E402
from uwarm_common.protocol import OpCommand, OpTarget, Refusal  # noqa: E402
from uwarm_common.secoc import make_command  # noqa: E402
from uwarm_common.verdict import VerdictFrames  # noqa: E402

PY = sys.executable
PATIENCE_S = 120.0  # the controller's start-up on a loaded host


def main() -> int:
    work = Path(tempfile.mkdtemp(prefix="uwarm-unauth-"))
    key = os.urandom(16)
    (work / "operator.key").write_bytes(key)
    (work / "operator.key").chmod(0o600)
    ctrl = subprocess.Popen([PY, "-m", "controller.cli", "-i", "udp_multicast", "--lockstep",
                             "--no-realtime", "--key-file", str(work / "operator.key"),
                             "--out", str(work)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    codec = load_codec()
    op = codec["OPERATOR_COMMAND"]
    challenge = Receiver(codec["CONTROLLER_CHALLENGE"], None)
    i_nonce = challenge.codec.index("CtrlChallenge_Nonce")
    verdicts = VerdictFrames(codec, "CONTROLLER_VERDICT", key)
    out = [0.0] * len(verdicts.codec.signals)
    bus = open_bus(interface="udp_multicast")
    result: dict[str, object] = {}
    try:
        def next_nonce(deadline: float) -> int:
            while time.monotonic() < deadline:
                msg = bus.recv(timeout=0.1)
                if msg is not None and msg.arbitration_id == challenge.codec.frame_id and \
                        challenge.accept(msg.data) == Status.OK:
                    return int(challenge.values[i_nonce])
            raise SystemExit("no CONTROLLER_CHALLENGE from the controller")

        # a nonce seen being drawn (as the tool does): it stays current for ~1 s
        first = next_nonce(time.monotonic() + PATIENCE_S)
        while (nonce := next_nonce(time.monotonic() + 5.0)) == first:
            pass
        for counter, frame in enumerate((
                make_command(op, 1, OpCommand.RESET),  # another tool, no key
                make_command(op, 2, OpCommand.RESET, 0, OpTarget.CONTROLLER, nonce, key))):
            bus.send(can.Message(arbitration_id=op.frame_id, is_extended_id=False, data=frame))
            if counter == 0:
                later = [next_nonce(time.monotonic() + 5.0) for _ in range(2)]  # after it
                result["nonce_after_unauthenticated"] = "same" if later[-1] == nonce \
                    else "rotated"
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            msg = bus.recv(timeout=0.1)
            if msg is not None and msg.arbitration_id == verdicts.codec.frame_id and \
                    verdicts.check(msg.data, nonce, out) == "verified":
                result["verdict"] = Refusal(int(out[verdicts.index("LastRefusal")])).name
                break
        else:
            result["verdict"] = None
    finally:
        stop_processes(ctrl)
        bus.shutdown()
    summary = json.loads((work / "controller_summary.json").read_text())
    result["refusals"] = [e["event"] for e in summary.get("events", [])
                          if e["event"].startswith("refused")]
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
