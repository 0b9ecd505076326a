"""Secured classic: a spoofer without the key feeds a live controller forged encoder samples.

Run inside an isolated namespace (the test does): prints one JSON object.  The pair runs in
real time with ``--secured-classic``; a watcher with the key follows the state and records
genuine ENCODER_FEEDBACK + ENCODER_AUTH pairs.  Once the controller is ACTIVE, every
millisecond, from this process: a forged ENCODER_FEEDBACK that continues the stream (the
next truncated freshness, a valid epoch-bound CRC, joint 1 at FORGED_COUNTS) with its
ENCODER_AUTH made with another key, and a recorded genuine pair replayed.  The controller may
use none of them: its trace has no sample at the forged angle, and its summary counts every
spoofed frame refused.  Every step waits for a condition seen on the bus or in a file, never
for a fixed time.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import can
import numpy as np

from uwarm_common.codec import Receiver, Status
from uwarm_common.protocol import epoch_bits
from uwarm_common.secured import ClassicSecuredReceiver, ClassicSecuredTransmitter, cyclic_receiver
from uwarm_common.timing import now_ns

sys.path.insert(0, str(Path(__file__).parent))
from scenario_fd_spoof import Watch, node, node_log  # noqa: E402
from scenario_support import host_exit, stop_processes  # noqa: E402

ROUNDS = 1000  # 1 s of spoofing at 1 kHz
FORGED_COUNTS = -6_000_000  # joint 1 at -36 rad: no genuine sample comes near it
ACTIVE_FRAMES = 300  # genuine torque frames while ACTIVE before the spoofing starts


class FeedbackWatch(Watch):
    """The launcher's monitor, plus the controller's rejected count from its status and a
    recording of the genuine feedback pairs."""

    def __init__(self, key: bytes) -> None:
        super().__init__(key, fd=False)
        self.fb_id = self.codec["ENCODER_FEEDBACK"].frame_id
        self.auth_id = self.codec["ENCODER_AUTH"].frame_id
        status = self.codec["CONTROLLER_STATUS"]
        self.rx_ctrl = Receiver(status, None)
        self.i_ctrl_rejected = status.index("CtrlStatus_Rejected")
        self.ctrl_rejected = -1
        self.pairs: list[tuple[bytes, bytes]] = []
        self._last_fb = b""
        self.spoofing = False
        # the genuine stream, verified with the key: spoofed frames (ours looped back
        # included) cannot move it, so the forger always has the stream's next value
        # (a real-time receiver: after frames it missed, it finds the stream again)
        rx = cyclic_receiver(self.codec, "ENCODER_FEEDBACK", 3, key)
        assert isinstance(rx, ClassicSecuredReceiver) and rx.authenticator is not None
        self.genuine = rx
        challenge = self.codec["PLANT_CHALLENGE"]
        self.rx_challenge = Receiver(challenge, None)
        self.i_epoch = challenge.index("PlantChallenge_EncoderEpoch")

    def pump(self, timeout: float = 0.01) -> None:
        m = self.bus.recv(timeout)
        while m is not None:
            fid = m.arbitration_id
            if fid == self.rx_ctrl.codec.frame_id:
                self.rx_ctrl.reset()  # a passive node: no counter history
                if self.rx_ctrl.accept(m.data) == Status.OK:
                    self.ctrl_rejected = int(self.rx_ctrl.values[self.i_ctrl_rejected])
            if fid == self.rx_challenge.codec.frame_id:
                self.rx_challenge.reset()
                if self.rx_challenge.accept(m.data) == Status.OK and self.genuine.needs_sync:
                    self.genuine.synchronise(int(self.rx_challenge.values[self.i_epoch]))
            elif fid == self.fb_id:
                self.genuine.hold(m.data, now_ns())
                self._last_fb = bytes(m.data)
            elif fid == self.auth_id and self.genuine.authenticate(
                    m.data, now_ns()) == Status.OK and not self.spoofing:
                self.pairs.append((self._last_fb, bytes(m.data)))
            self._seen(m)
            m = self.bus.recv(0.0)

    def _seen(self, m: can.Message) -> None:
        """The base watcher's view (state, streams, plant status) of one frame."""
        self.monitor(m)
        if m.arbitration_id == self.rx_plant.codec.frame_id:
            self.rx_plant.reset()
            if self.rx_plant.accept(m.data) == Status.OK:
                self.plant_rejected = int(self.rx_plant.values[self.i_plant_rejected])
        if m.arbitration_id == self.torque_id and self.monitor.state == "ACTIVE":
            self.torque_frames += 1

    def send_frame(self, fid: int, data: bytes | bytearray) -> None:
        self.bus.send(can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=False))


def main() -> None:
    work = Path(tempfile.mkdtemp(prefix="uwarm-fb-spoof-"))
    key_file = work / "frame.key"
    key_file.write_bytes(os.urandom(16))
    key_file.chmod(0o600)
    w = FeedbackWatch(key_file.read_bytes())
    ctrl = node("controller.cli", key_file, "--enable-on-start", "--feedback-timeout", "50",
                "--run-dir", str(work / "c"), fd=False)
    status_id = w.codec["CONTROLLER_STATUS"].frame_id
    w.until(lambda: w.monitor.counts.get(status_id, 0) > 0, "the controller's status")
    plant = node("plant_emulator.cli", key_file, "--run-dir", str(work / "p"), fd=False)
    out: dict[str, Any] = {}
    try:
        w.until(lambda: w.monitor.state in ("ACTIVE", "FAULT"), "ACTIVE")
        if w.monitor.state == "FAULT":  # enable-on-start does not try again
            host_exit("the controller faulted before it was ACTIVE (its summary says why)")
        w.until(lambda: w.torque_frames >= ACTIVE_FRAMES and len(w.pairs) >= 100,
                "torque frames while ACTIVE and genuine feedback pairs")
        w.until(lambda: w.ctrl_rejected >= 0, "the controller's rejected count")
        w.spoofing = True
        rejected_before = w.ctrl_rejected
        fb = w.codec["ENCODER_FEEDBACK"]
        forger = ClassicSecuredTransmitter(fb, os.urandom(16), epoch_bits(w.codec, fb.name),
                                           freshness=0, authenticator=w.codec["ENCODER_AUTH"])
        forger.values[fb.index("Encoder_Joint1")] = FORGED_COUNTS
        sent = {"forged_pairs": 0, "replayed_pairs": 0}
        states: set[str] = set()
        next_round = time.monotonic()
        for i in range(ROUNDS):
            while time.monotonic() < next_round:  # one round per millisecond
                w.pump(max(0.0, next_round - time.monotonic()))
            next_round += 0.001
            # one or two ahead of where the controller is: a valid CRC, a MAC to check
            forger.full = w.genuine.full + 2
            w.send_frame(w.fb_id, forger.pack())
            w.send_frame(w.auth_id, forger.auth_buffer)
            sent["forged_pairs"] += 1
            replay_fb, replay_auth = w.pairs[-1 - i % len(w.pairs)]  # newest first
            w.send_frame(w.fb_id, replay_fb)
            w.send_frame(w.auth_id, replay_auth)
            sent["replayed_pairs"] += 1
            states.add(w.monitor.state or "")
        spoofed = 2 * (sent["forged_pairs"] + sent["replayed_pairs"])
        out["sent"] = sent
        out["states_while_spoofing"] = sorted(states)
        # every spoofed frame reached the controller and was judged: its own count says so
        w.until(lambda: w.ctrl_rejected - rejected_before >= spoofed,
                "the controller's rejected count covering every spoofed frame")
        out["ctrl_rejected_during"] = w.ctrl_rejected - rejected_before
        out["watcher_verified"] = w.genuine.accepted
    finally:
        stop_processes(ctrl, plant)
        w.bus.shutdown()
    summary = json.loads((work / "c" / "controller_summary.json").read_text())
    frames = summary["frames"]
    out["controller"] = {k: frames[k] for k in (
        "encoder_accepted", "encoder_auth_accepted", "encoder_auth_rejected",
        "encoder_unauthenticated", "rejected", "bus_conflict_windows")}
    out["controller_fault"] = summary.get("fault")
    out["plant_auth_sent"] = json.loads(
        (work / "p" / "plant_summary.json").read_text())["encoder_auth_sent"]
    header, data = node_log(work / "c", "controller_trace")
    q1 = data[:, header.index("q1")]
    forged_q1 = FORGED_COUNTS / w.codec.encoder_counts_per_rev(fb.name, "Encoder_Joint1") \
        * 2 * np.pi
    out["trace_cycles"] = int(q1.size)
    out["samples_at_forged_angle"] = int(np.count_nonzero(np.abs(q1 - forged_q1) < 1.0))
    out["trace_q1_range"] = [float(np.nanmin(q1)), float(np.nanmax(q1))]
    out["work"] = str(work)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
