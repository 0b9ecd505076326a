"""``uwarm-hil run`` under odd traffic, then an e-stop (run inside an isolated namespace).

Into a running pair: a CRC-valid CONTROLLER_STATUS with an unknown state value (9), one
CRC-valid status frame saying INIT, one with a bad CRC, one too short, and a datagram that is
not a python-can message at all.  The run must go on through all of them (checked: the
controller's own status frames keep arriving and the launcher is still running), then an
ESTOP from the operator must end it early, with exit 1 and the reason in summary.json.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can

from uwarm_common.bus import ISOLATED_GROUP, ISOLATED_PORT, open_bus
from uwarm_common.codec import load_codec
from uwarm_common.e2e import e2e_crc
from uwarm_common.protocol import OpCommand, State
from uwarm_hil.bus.operator import OperatorLink

PY = sys.executable


def status_frame(data_id: int, frame_id: int, state: int, counter: int) -> can.Message:
    body = bytearray(8)
    body[1] = (state << 4) | (counter & 0xF)
    body[0] = e2e_crc(data_id, bytes(body[1:]))
    return can.Message(arbitration_id=frame_id, data=body, is_extended_id=False)


def wait_status(bus: can.BusABC, codec_status, want: State | None, frames: int,
                timeout: float) -> int:
    """Read status frames until ``frames`` of them (in state ``want``) came; returns count."""
    out = [0.0] * len(codec_status.signal_names)
    i_state = codec_status.index("CtrlStatus_State")
    seen = 0
    end = time.monotonic() + timeout
    while seen < frames and time.monotonic() < end:
        try:
            msg = bus.recv(0.1)
        except can.CanOperationError:  # the stray datagram reaches us too
            continue
        if msg is None or msg.arbitration_id != codec_status.frame_id:
            continue
        if codec_status.decode(msg.data, out) == 0 and (want is None or
                                                        int(out[i_state]) == want):
            seen += 1
    return seen


def main() -> None:
    d = Path(tempfile.mkdtemp())
    codec = load_codec()
    st = codec["CONTROLLER_STATUS"]
    bus = open_bus({"interface": "udp_multicast"})
    run = subprocess.Popen([PY, "-m", "uwarm_hil.cli", "run", "-i", "udp_multicast",
                            "--duration", "120", "--out", str(d), "--quiet"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    result: dict[str, object] = {"dir": str(d)}
    try:
        result["active_frames"] = wait_status(bus, st, State.ACTIVE, 5, 60.0)
        for frame in (status_frame(st.data_id, st.frame_id, 9, 3),
                      status_frame(st.data_id, st.frame_id, int(State.INIT), 7)):
            bus.send(frame)
        bad_crc = status_frame(st.data_id, st.frame_id, int(State.FAULT), 1)
        bad_crc.data[0] ^= 0xFF
        bus.send(bad_crc)
        bus.send(can.Message(arbitration_id=st.frame_id, data=b"\x01\x02\x03",
                             is_extended_id=False))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
            raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
            raw.sendto(b"not msgpack \xc1", (ISOLATED_GROUP, ISOLATED_PORT))
        # the pair and the launcher go on: 30 more ACTIVE status frames (0.3 s of run)
        result["active_after_odd"] = wait_status(bus, st, State.ACTIVE, 30, 30.0)
        result["running_after_odd"] = run.poll() is None
        t_estop = time.monotonic()
        OperatorLink(bus, codec).send(OpCommand.ESTOP)
        out, err = run.communicate(timeout=120)
        result["seconds_to_end"] = time.monotonic() - t_estop
        result["rc"] = run.returncode
        result["stdout"] = out
        result["stderr"] = err
        result["summary"] = json.loads((d / "summary.json").read_text())
    finally:
        if run.poll() is None:
            run.kill()
        bus.shutdown()
    print(json.dumps(result))


if __name__ == "__main__":
    main()
