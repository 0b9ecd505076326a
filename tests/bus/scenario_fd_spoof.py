"""A secured profile against a spoofer without the key, with the controller dead.

``--secured-classic``: the secured classic profile (8-byte frames, 24-bit MAC) instead of
``--fd``; the forged frames then continue the stream's truncated freshness (the plant's next
value, epoch-bound CRC valid) and the third kind are the unsecured classic layout, CRC bound
to the stream's epoch.

Run inside an isolated namespace (the test does): prints one JSON object.  The pair runs in
real time with ``--fd`` (plant watchdog 20 ms, its default); a watcher that has the key
follows the tracking error and records the genuine torque frames.  Then the controller is
SIGKILLed and, from this process, every millisecond: one forged torque frame (valid CRC,
fresh clock freshness, +20 N m, MAC made with another key), one replayed genuine torque
frame, and one classic E2E torque frame on the same ID.  None may feed the plant's watchdog.
Every step waits for a condition seen on the bus, never for a fixed time.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import numpy as np

from uwarm_common.bus import open_bus
from uwarm_common.codec import Receiver, Status, load_codec
from uwarm_common.frames import make_torque_frame
from uwarm_common.protocol import epoch_bits
from uwarm_common.runlog import PARTIAL_SUFFIX, recover_partial
from uwarm_common.secured import (
    CLASSIC_DBC_PATH,
    FD_DBC_PATH,
    ClassicSecuredTransmitter,
    SecuredTransmitter,
    node_clock_us,
)
from uwarm_hil.bus.monitor import LiveMonitor

sys.path.insert(0, str(Path(__file__).parent))
from frame_match import unsent_frames_applied  # noqa: E402
from scenario_support import pump_until  # noqa: E402

PY = sys.executable
PATIENCE_S = 60.0
SPOOF_NM = 20.0
ACTIVE_TORQUE_FRAMES = 1000  # genuine frames while ACTIVE before the kill (tracking, replays)
SPOOF_AFTER_TRIP = 500  # rounds of spoofing after the watchdog bit was seen (0.5 s >> 20 ms)


class Watch:
    """A passive node with the key: the launcher's monitor (state, tracking error, verified
    torque and encoder streams) plus a recording of the genuine torque frames."""

    def __init__(self, key: bytes, fd: bool = True) -> None:
        self.fd = fd
        self.codec = load_codec(FD_DBC_PATH if fd else CLASSIC_DBC_PATH)
        self.bus = open_bus(interface="udp_multicast", fd=fd)
        self.monitor = LiveMonitor(self.codec, key)
        self.torque_id = self.codec["TORQUE_COMMAND"].frame_id
        self.recorded: list[bytes] = []
        self.recording = True
        self.torque_frames = 0  # verified genuine torque frames while ACTIVE
        status = self.codec["PLANT_STATUS"]
        self.rx_plant = Receiver(status, None)
        self.i_plant_rejected = status.index("PlantStatus_Rejected")
        self.plant_rejected = -1  # the plant's count of rejected frames, from its status

    def pump(self, timeout: float = 0.01) -> None:
        m = self.bus.recv(timeout)
        while m is not None:
            streams = self.monitor.streams
            before = getattr(streams.rx_torque, "accepted", 0)  # a SecuredReceiver: we have the key
            self.monitor(m)
            if m.arbitration_id == self.rx_plant.codec.frame_id:
                self.rx_plant.reset()  # a passive node: no counter history
                if self.rx_plant.accept(m.data) == Status.OK:
                    self.plant_rejected = int(self.rx_plant.values[self.i_plant_rejected])
            if m.arbitration_id == self.torque_id and self.recording and \
                    getattr(streams.rx_torque, "accepted", 0) > before:
                self.recorded.append(bytes(m.data))
                if self.monitor.state == "ACTIVE" and streams.torque.enable:
                    self.torque_frames += 1
            m = self.bus.recv(0.0)

    def until(self, predicate: Callable[[], bool], what: str) -> None:
        pump_until(self.pump, predicate, what, PATIENCE_S)

    def send(self, data: bytes, fd: bool | None = None) -> None:
        fd = self.fd if fd is None else fd
        self.bus.send(can.Message(arbitration_id=self.torque_id, data=data, is_fd=fd,
                                  bitrate_switch=fd, is_extended_id=False))


def node(module: str, key_file: Path, *extra: str, fd: bool = True
         ) -> subprocess.Popen[bytes]:
    profile = "--fd" if fd else "--secured-classic"
    return subprocess.Popen([PY, "-m", module, "-i", "udp_multicast", profile,
                             "--frame-key-file", str(key_file), *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def node_log(run_dir: Path, name: str) -> tuple[list[str], np.ndarray]:
    """A node's per-cycle log: its CSV, or what a killed node left (the growing file)."""
    csv = (run_dir / f"{name}.csv") if (run_dir / f"{name}.csv").exists() \
        else recover_partial(run_dir / f"{name}{PARTIAL_SUFFIX}")
    assert csv is not None, f"no {name} in {run_dir}"
    return csv.read_text().split("\n", 1)[0].split(","), \
        np.loadtxt(csv, delimiter=",", skiprows=1)


def tracking_from_controller_log(run_dir: Path) -> dict[str, float]:
    """RMS and max tracking error [mrad] over every cycle the (killed) controller's law ran."""
    header, data = node_log(run_dir, "controller_trace")
    e = np.stack([data[:, header.index("q1d")] - data[:, header.index("q1")],
                  data[:, header.index("q2d")] - data[:, header.index("q2")]])
    return {"cycles": int(e.shape[1]), "rms_mrad": float(np.sqrt(np.mean(e ** 2)) * 1e3),
            "max_mrad": float(np.abs(e).max() * 1e3)}


def watchdog_from_plant_log(run_dir: Path, kill_t: float, lsb_nm: float) -> dict[str, Any]:
    """From the plant's own per-period log: the last trip of its watchdog (it must come after
    the kill and hold to the end, through the spoofing), the periods from the last new torque
    frame (a new latency sample) to it, and any period with the spoofed torque applied.
    Plant time: a stall of the machine cannot stretch it."""
    header, data = node_log(run_dir, "plant_trace")
    wd, lat = data[:, header.index("watchdog")], data[:, header.index("latency_us")]
    tau, t = data[:, header.index("tau1")], data[:, header.index("t")]
    step = data[:, header.index("step")]  # plant periods, locked to the wall clock
    trip = int(np.nonzero(wd == 0)[0][-1]) + 1  # the watchdog is tripped from here to the end
    last_valid = int(np.nonzero(lat[1:trip] != lat[: trip - 1])[0][-1] + 1)
    periods = int(step[trip] - step[last_valid])
    # in plant periods (its step), and how many of them it could not run (a stall of its
    # own: it checks its watchdog only when it runs)
    return {"plant_periods_until_watchdog": periods,
            "plant_periods_skipped_meanwhile": periods - (trip - last_valid),
            "trip_after_kill": bool(t[trip] >= kill_t),
            "periods_tripped_at_end": int(step[-1] - step[trip]) + 1,  # plant periods too
            "periods_with_spoofed_torque": int(np.count_nonzero(
                np.abs(tau - SPOOF_NM) < lsb_nm / 2))}  # the value on the DBC's grid


def main() -> None:
    work = Path(tempfile.mkdtemp(prefix="uwarm-fd-spoof-"))
    key_file = work / "fd.key"
    key = os.urandom(16)
    key_file.write_bytes(key)
    key_file.chmod(0o600)
    fd = "--secured-classic" not in sys.argv[1:]
    w = Watch(key, fd)
    out: dict[str, Any] = {}
    ctrl = node("controller.cli", key_file, "--enable-on-start", "--feedback-timeout", "50",
                "--run-dir", str(work / "c"), fd=fd)
    # as the launcher does: the plant (and the arm's motion) starts once the controller is up
    status_id = w.codec["CONTROLLER_STATUS"].frame_id
    w.until(lambda: w.monitor.counts.get(status_id, 0) > 0, "the controller's status")
    plant = node("plant_emulator.cli", key_file, "--run-dir", str(work / "p"), fd=fd)
    w.until(lambda: w.monitor.state == "ACTIVE", "ACTIVE")
    w.until(lambda: w.torque_frames >= ACTIVE_TORQUE_FRAMES, "torque frames while ACTIVE")
    w.recording = False
    sim_at_kill = w.monitor.sim_time or 0.0
    ctrl.send_signal(signal.SIGKILL)
    ctrl.wait()

    # the attacker: no key (a CMAC with another one), a clock as good as the nodes'
    tq = w.codec["TORQUE_COMMAND"]
    forger: SecuredTransmitter | ClassicSecuredTransmitter
    if fd:
        forger = SecuredTransmitter(tq, os.urandom(16), clock_us=node_clock_us)
    else:  # the next value of the stream it saw: the plant's candidate, valid CRC
        fb_id = w.codec["ENCODER_FEEDBACK"].frame_id
        seen = w.monitor.counts.get(fb_id, 0)  # the dead controller's last frames drained
        w.until(lambda: w.monitor.counts.get(fb_id, 0) >= seen + 3, "3 feedback frames")
        rx_torque = w.monitor.streams.rx_torque
        assert isinstance(rx_torque, Receiver)  # the bound stream's view, without the MAC
        last = rx_torque.freshness
        forger = classic_forger = ClassicSecuredTransmitter(tq, os.urandom(16), epoch_bits(w.codec,
                                           "TORQUE_COMMAND"), freshness=last + 1)
    i1, i2, i_en = forger.codec.indices("TorqueCmd_Joint1", "TorqueCmd_Joint2",
                                        "TorqueCmd_Enable")
    forger.values[i1], forger.values[i2], forger.values[i_en] = SPOOF_NM, 0.0, 1.0
    if fd:
        forger.counter = (w.monitor.streams.torque.counter + 1) % forger.codec.counter_modulus
    classic = load_codec()
    replays = [f for f in w.recorded if f]
    sent = {"forged": 0, "replayed": 0, "classic": 0}
    rounds_after_trip = -1
    streams = w.monitor.streams
    w.until(lambda: w.plant_rejected >= 0, "the plant's status")
    rejected_before = w.plant_rejected
    next_round = time.monotonic()
    while rounds_after_trip < SPOOF_AFTER_TRIP:
        while time.monotonic() < next_round:  # one round per millisecond, as a 1 kHz sender
            w.pump(max(0.0, next_round - time.monotonic()))
        next_round += 0.001
        if not fd:
            classic_forger.full = last + 1  # the plant's anchor stays: always its next candidate
        w.send(bytes(forger.pack()))
        sent["forged"] += 1
        w.send(replays[sent["replayed"] % len(replays)])
        sent["replayed"] += 1
        w.send(make_torque_frame(classic, sent["classic"] % 16, SPOOF_NM, 0.0, True,
                                 freshness=None if fd else last + 1), fd=False)
        sent["classic"] += 1
        if rounds_after_trip < 0 and streams.feedback.watchdog_tripped:
            rounds_after_trip = 0
        elif rounds_after_trip >= 0:
            rounds_after_trip += 1
            if not streams.feedback.watchdog_tripped:
                out["watchdog_bit_cleared_while_spoofing"] = True
        if sent["forged"] > 20_000:
            raise SystemExit("the plant's watchdog bit never showed")
    out["sent"] = sent
    # every spoofed frame reached the plant and was judged: its own count says so
    w.until(lambda: w.plant_rejected - rejected_before >= sum(sent.values()),
            "the plant's rejected count covering every spoofed frame")
    out["watchdog_bit_at_end"] = streams.feedback.watchdog_tripped
    plant.send_signal(signal.SIGTERM)
    out["plant_exit"] = plant.wait(timeout=PATIENCE_S)
    w.bus.shutdown()
    summary = json.loads((work / "p" / "plant_summary.json").read_text())
    out["plant"] = {k: summary[k] for k in ("rejected", "watchdog_trips", "bus_conflict",
                                            "torque_frames_accepted", "secured_cyclic_frames")}
    # the plant status seen last before the kill: the kill came later in plant time
    out["plant_log"] = watchdog_from_plant_log(work / "p", sim_at_kill,
                                               tq.signal("TorqueCmd_Joint1").scale)
    out["controller_tracking"] = tracking_from_controller_log(work / "c")
    # byte-exact: the frames the plant accepted against those the (killed) controller sent,
    # each logged before it went on the bus
    node_log(work / "c", "controller_torque_tx")
    out["torque_frames"] = unsent_frames_applied(work / "c", work / "p")
    out["work"] = str(work)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
