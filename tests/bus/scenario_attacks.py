"""An attacker's process against a running real-time pair, over the isolated bus.

Run inside an isolated namespace (the test does): prints one JSON object.  Phases, each
waiting for conditions seen on the bus, never for fixed times:

1. malformed datagrams (python-can's own receiver rejects them) -> both nodes keep running;
2. replays of frames recorded more than a second earlier (feedback, torque, an authenticated
   ENABLE) -> refused;
3. a spoofed torque stream (valid CRC and epoch, counter = the controller's + 1, +20 N m)
   -> BUS_CONFLICT on both sides, latched zero torque;
4. a spoofed encoder stream (+0.3 rad) -> BUS_CONFLICT.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import msgpack

from uwarm_common.bus import ISOLATED_GROUP, ISOLATED_PORT, open_bus
from uwarm_common.codec import Receiver, Status, load_codec
from uwarm_common.frames import make_feedback_frame, make_torque_frame
from uwarm_common.observer import StreamObserver
from uwarm_common.protocol import FaultReason, State

sys.path.insert(0, str(Path(__file__).parent))
from scenario_support import HOST_FAULTS, host_exit, pump_until  # noqa: E402

PY = sys.executable
BUS = ["-i", "udp_multicast"]
PATIENCE_S = 60.0
RECOVER_TRIES = 12
SPOOF_NM = 20.0


def malformed_datagrams() -> list[bytes]:
    """Frames python-can's receiver refuses (Message(check=True) raises)."""
    base = {"timestamp": 0.0, "arbitration_id": 0x101, "is_extended_id": False,
            "is_remote_frame": False, "is_error_frame": False, "channel": None, "dlc": 8,
            "data": bytes(8), "is_fd": False, "bitrate_switch": False,
            "error_state_indicator": False}
    kinds = [{"dlc": 5},  # DLC does not match the data length
             {"arbitration_id": 0x900},  # an 11-bit ID >= 0x800
             {"data": bytes(9), "dlc": 9},  # 9 data bytes in a classic frame
             {"bitrate_switch": True}]  # BRS on a classic frame
    return [msgpack.packb(base | k, use_bin_type=True) for k in kinds]


class Attacker:
    def __init__(self) -> None:
        self.codec = load_codec()
        self.bus = open_bus(interface="udp_multicast")
        self.streams = StreamObserver(self.codec)
        c = self.codec
        self.rx_status = Receiver(c["CONTROLLER_STATUS"], None)
        self.i_state, self.i_fault, self.i_rej = c["CONTROLLER_STATUS"].indices(
            "CtrlStatus_State", "CtrlStatus_FaultReason", "CtrlStatus_Rejected")
        self.rx_plant = Receiver(c["PLANT_STATUS"], None)
        self.i_plant_rej = c["PLANT_STATUS"].index("PlantStatus_Rejected")
        self.state: State | None = None
        self.fault = 0
        self.ctrl_rejected = self.plant_rejected = -1
        self.status_seen = 0
        self.active_seen = False  # an ACTIVE status since the flag was cleared
        self.recorded: list[can.Message] = []  # every frame, for the replay phase
        self.recording = True
        self.receive_errors = 0  # the attacker's own python-can refuses the bad datagrams too
        self.torque_at = self.feedback_at = 0.0

    def pump(self, timeout: float = 0.01) -> None:
        while True:
            try:
                m = self.bus.recv(timeout)
            except Exception:  # noqa: BLE001 - our own malformed datagrams
                self.receive_errors += 1
                continue
            if m is None:
                return
            timeout = 0.0
            if self.recording:
                self.recorded.append(m)
            kind = self.streams.accept(m)
            if kind == "torque":
                self.torque_at = m.timestamp
            elif kind == "feedback":
                self.feedback_at = m.timestamp
            if m.arbitration_id == self.rx_status.codec.frame_id:
                self.rx_status.reset()
                if self.rx_status.accept(m.data) == Status.OK:
                    v = self.rx_status.values
                    self.state, self.fault = State(int(v[self.i_state])), int(v[self.i_fault])
                    self.active_seen |= self.state == State.ACTIVE
                    self.ctrl_rejected = int(v[self.i_rej])
                    self.status_seen += 1
            elif m.arbitration_id == self.rx_plant.codec.frame_id:
                self.rx_plant.reset()
                if self.rx_plant.accept(m.data) == Status.OK:
                    self.plant_rejected = int(self.rx_plant.values[self.i_plant_rej])

    def until(self, predicate: Callable[[], bool], what: str) -> None:
        pump_until(self.pump, predicate, what, PATIENCE_S)

    def next_status(self, n: int = 2) -> None:
        seen = self.status_seen
        self.until(lambda: self.status_seen >= seen + n, f"{n} status frames")

    def send(self, fid: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))


def node(module: str, run_dir: str, *extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([PY, "-m", module, *BUS, "--run-dir", run_dir, *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def operator(a: Attacker, *args: str) -> str:
    """The operator CLI, while the attacker keeps listening (and recording)."""
    proc = subprocess.Popen([PY, "-m", "uwarm_hil.cli", "operator", *args, *BUS],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    a.until(lambda: proc.poll() is not None, f"operator {' '.join(args)}")
    return (proc.stdout.read() if proc.stdout else "").strip()


def current_freshness(rx: Receiver, last_at: float) -> int:
    """The genuine stream's freshness now: the last one seen plus one per millisecond since
    (a real attacker keeps in step with the 1 kHz stream)."""
    return rx.freshness + max(0, round((time.time() - last_at) * 1000))


def recover(a: Attacker, out: dict[str, Any], label: str) -> None:
    """Authenticated RESET of both nodes, then ENABLE, until ACTIVE.  On this shared VM a
    node can stall past its timeout (ENABLE refused FEEDBACK_NOT_FRESH, or ACTIVE and then
    FEEDBACK_STALE), and a starved operator tool can answer a nonce that expired meanwhile
    (STALE_NONCE): each such try is kept in the output and repeated (bounded); anything else
    fails the scenario."""
    out[label] = []
    for _ in range(RECOVER_TRIES):
        if a.state != State.READY or a.streams.feedback.plant_fault:
            verdict = operator(a, "reset")
            out[label].append(verdict)
            seen = a.status_seen
            a.until(lambda s=seen: a.status_seen >= s + 3, "status after RESET")
            if a.state != State.READY or a.streams.feedback.plant_fault:
                if "STALE_NONCE" not in verdict and a.fault not in HOST_FAULTS:
                    raise SystemExit(f"{label}: RESET gave {verdict!r}, state {a.state}")
                continue
        a.active_seen = False
        verdict = operator(a, "enable")
        out[label].append(verdict)
        seen = a.status_seen
        a.until(lambda s=seen: a.active_seen or a.status_seen >= s + 3, "status after ENABLE")
        if a.active_seen and a.state == State.ACTIVE:
            return
        transient = ("FEEDBACK_NOT_FRESH", "STALE_NONCE")
        if not any(t in verdict for t in transient) and not (
                a.state == State.FAULT and a.fault in HOST_FAULTS):
            raise SystemExit(f"{label}: ENABLE gave {verdict!r}, state {a.state}")
    host_exit(f"{label}: not ACTIVE after {RECOVER_TRIES} tries (timing faults): {out[label]}")


def main() -> None:
    work = Path(tempfile.mkdtemp(prefix="uwarm-attack-"))
    key = work / "operator.key"
    key.write_bytes(os.urandom(16))
    key.chmod(0o600)
    os.environ["UWARM_KEY_FILE"] = str(key)  # both nodes and the operator tool read it
    a = Attacker()
    out: dict[str, Any] = {}
    ctrl = node("controller.cli", str(work / "c"), "--enable-on-start", "--feedback-timeout",
                "50")
    plant = node("plant_emulator.cli", str(work / "p"), "--watchdog-ms", "50")
    a.until(lambda: a.state == State.ACTIVE, "ACTIVE")
    a.until(lambda: a.streams.torque.counter >= 0 and a.streams.feedback.counter >= 0,
            "both streams decoded")
    # an authenticated ENABLE the attacker captures (the controller is ACTIVE: refused as
    # STATE_FORBIDS, but its bytes are what a replay would reuse)
    out["operator_enable_while_active"] = operator(a, "enable")
    a.next_status(30)  # > 0.3 s of traffic to replay later

    # 1. malformed datagrams: raw UDP to the group, as a broken or hostile node would send
    bad = malformed_datagrams()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
        for _ in range(5):
            for datagram in bad:
                raw.sendto(datagram, (ISOLATED_GROUP, ISOLATED_PORT))
    a.until(lambda: a.receive_errors + getattr(a.bus, "undecodable", 0) >= 20,
            "the attacker's own receiver saw all 20")
    a.next_status()
    out["after_malformed"] = {"state": a.state.name if a.state else None,
                              "fault": FaultReason(a.fault).name,
                              "alive": [ctrl.poll() is None, plant.poll() is None]}
    if a.state != State.ACTIVE:  # the next step starts from ACTIVE again
        recover(a, out, "after_malformed_recovery")

    # 2. replays, > 1 s old
    a.recording = False
    a.next_status(100)  # 100 status periods: the recording is now more than a second old
    old = [m for m in a.recorded if time.time() - m.timestamp > 1.0]
    fb_id, tq_id = a.streams.feedback_id, a.streams.torque_id
    op_id = a.codec["OPERATOR_COMMAND"].frame_id
    replay_fb = [m for m in old if m.arbitration_id == fb_id][:200]
    replay_ops = [m for m in old if m.arbitration_id == op_id]
    ctrl_rej0 = a.ctrl_rejected
    for m in replay_fb + replay_ops:
        a.send(m.arbitration_id, bytes(m.data))
    # every replayed frame is refused and counted (a CRC-8 collision lets about 1 in 4,000
    # through; see docs/threat-model.md): wait until the count says so
    a.until(lambda: a.ctrl_rejected - ctrl_rej0 >= len(replay_fb) - 5, "replays counted")
    a.next_status(3)
    out["replay"] = {"feedback_frames": len(replay_fb), "operator_frames": len(replay_ops),
                     "controller_rejected_delta": a.ctrl_rejected - ctrl_rej0,
                     "state_after": a.state.name if a.state else None,
                     "fault_after": FaultReason(a.fault).name}
    recover(a, out, "after_replay")

    # 3. a spoofed torque stream: the epoch and counter read off the bus, CRC valid
    before = a.state
    spoofed = 0
    while a.state != State.FAULT and spoofed < 2000:
        a.pump(0.0)
        if a.streams.rx_torque.freshness >= 0:
            fresh = current_freshness(a.streams.rx_torque, a.torque_at)
            a.send(tq_id, make_torque_frame(a.codec, 0, SPOOF_NM, 0.0, True,
                                            freshness=fresh + 1))
            spoofed += 1
        a.pump(0.0005)
    a.next_status()
    out["spoof_torque"] = {"state_before": before.name if before else None,
                           "frames_sent": spoofed, "state": a.state.name if a.state else None,
                           "fault": FaultReason(a.fault).name,
                           "plant_fault_bit": a.streams.feedback.plant_fault}

    recover(a, out, "after_spoof_torque")

    # 4. a spoofed encoder stream: +0.3 rad
    counts = round(0.3 * a.codec.encoder_counts_per_rev("ENCODER_FEEDBACK", "Encoder_Joint1")
                   / (2 * math.pi))
    spoofed = 0
    while a.state == State.ACTIVE and spoofed < 2000:
        a.pump(0.0)
        if a.streams.rx_feedback.freshness >= 0:
            fresh = current_freshness(a.streams.rx_feedback, a.feedback_at)
            fb = a.streams.feedback
            a.send(fb_id, make_feedback_frame(a.codec, 0, int(fb.counts1) + counts,
                                              int(fb.counts2), freshness=fresh + 1))
            spoofed += 1
        a.pump(0.0005)
    a.next_status()
    out["spoof_encoder"] = {"frames_sent": spoofed, "state": a.state.name if a.state else None,
                            "fault": FaultReason(a.fault).name}
    for proc in (ctrl, plant):
        proc.send_signal(signal.SIGTERM)
    out["exit_codes"] = [proc.wait(timeout=PATIENCE_S) for proc in (ctrl, plant)]
    a.bus.shutdown()
    out["controller"] = json.loads((work / "c" / "controller_summary.json").read_text())["frames"]
    plant_summary = json.loads((work / "p" / "plant_summary.json").read_text())
    out["plant"] = {k: plant_summary[k] for k in ("rejected", "bus_conflicts_latched",
                                                  "bus_conflict", "operator_refusals")}
    trace = (work / "p" / "plant_trace.csv").read_text().splitlines()
    header = trace[0].split(",")
    i_tau = header.index("tau1")
    out["plant_periods_with_spoofed_torque"] = sum(
        1 for line in trace[1:] if float(line.split(",")[i_tau]) == SPOOF_NM)
    out["work"] = str(work)
    out["controller_events"] = json.loads(
        (work / "c" / "controller_summary.json").read_text())["events"][-12:]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
