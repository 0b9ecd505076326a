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
from uwarm_common.protocol import OpCommand, Refusal, State
from uwarm_common.runlog import PARTIAL_SUFFIX, recover_partial
from uwarm_common.streams import Challenge, ChallengeFrames
from uwarm_hil.bus.operator import OperatorLink

sys.path.insert(0, str(Path(__file__).parent))
from scenario_support import HOST_FAULTS, host_exit  # noqa: E402

PY = sys.executable
BUS = ["-i", "udp_multicast"]
PATIENCE_S = 60.0  # generous: a loaded CI machine starts Python slowly
STALL_RETRIES = 12  # five were needed once with ~20 runnable processes on the 2 cores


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
        self.history: list[tuple[float, str, int]] = []  # (time, state, fault) changes seen
        self.stall_faults = 0
        self.challenge_id = c["CONTROLLER_CHALLENGE"].frame_id
        self.rx_challenge = Receiver(c["CONTROLLER_CHALLENGE"], None)
        self.challenge_frames = ChallengeFrames(c, "CONTROLLER_CHALLENGE")
        self.challenge = Challenge()
        self.refusals: list[str] = []  # each change of the controller's last refusal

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
                state, fault = State(int(v[self.i_state])), int(v[self.i_fault])
                if (state, fault) != (self.state, self.fault):
                    self.history.append((round(m.timestamp, 4), state.name, fault))
                self.state, self.fault = state, fault
                self.state_at = m.timestamp
                if self.state == State.FAULT and not self.fault_at:
                    self.fault_at = m.timestamp
                    self.torque_until_fault = self.torque_since_fb
            return
        if fid == self.challenge_id:
            self.rx_challenge.reset()
            if self.rx_challenge.accept(m.data) == Status.OK:
                self.challenge_frames.unpack(self.rx_challenge.values, self.challenge)
                name = Refusal(self.challenge.refusal).name
                if not self.refusals or self.refusals[-1] != name:
                    self.refusals.append(name)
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
                raise SystemExit(f"timed out waiting for: {what}; controller states seen: "
                                 f"{self.history[-12:]}")
            self.pump()

    def active_for(self, frames: int, what: str, enable: Callable[[], None]) -> None:
        """Wait until the controller has sent ``frames`` torque frames in one ACTIVE stretch.
        This shared VM stalls every process now and then (40 ms seen under load); a stall
        longer than the 20 ms feedback timeout faults the controller FEEDBACK_STALE, which
        is right, but not what this scenario tests: such a fault before a planned kill is
        counted (``stall_faults``, in the output), reset and re-enabled, and the step starts
        over.  Any other fault fails the scenario."""
        for _ in range(STALL_RETRIES):
            self.until(lambda: self.state in (State.ACTIVE, State.FAULT), what)
            if self.state == State.ACTIVE:
                self.mark()
                self.until(lambda: self.state == State.FAULT or (
                    self.torque_count >= frames and self.torque.enable), what)
                if self.state == State.ACTIVE:
                    return
            if self.fault not in HOST_FAULTS:
                raise SystemExit(f"{what}: the controller faulted (reason {self.fault}); "
                                 f"states seen: {self.history[-12:]}")
            self.stall_faults += 1
            seen = self.state_at
            self.op.send(OpCommand.RESET)
            self.until(lambda s=seen: self.state_at > s and self.state != State.FAULT,
                       "READY after RESET")
            self.enable(enable)
        host_exit(f"{what}: {STALL_RETRIES} timing faults in a row; states seen: "
                  f"{self.history[-12:]}")

    def enable(self, send: Callable[[], None]) -> int:
        """ENABLE until ACTIVE; each refusal (feedback not yet fresh) is answered on the bus
        by the next status frame, so every attempt waits for one.  ACTIVE counts when it was
        seen at all: a stall may fault it again before the next look (``active_for`` deals
        with that).  Returns the attempts."""
        for attempt in range(1, 41):
            seen, n = self.state_at, len(self.history)
            send()
            self.until(lambda s=seen, k=n: self._became_active(k) or (
                self.state_at > s + 0.05), "status after ENABLE")
            if self._became_active(n):
                return attempt
        # refused while the feedback is not fresh: a pair the host keeps stalling
        host_exit(f"ENABLE refused 40 times, last refusal {self.refusals[-5:]}; "
                  f"states seen: {self.history[-12:]}")
        return 0

    def _became_active(self, since: int) -> bool:
        return self.state == State.ACTIVE or any(h[1] == "ACTIVE" for h in self.history[since:])


def controller(*extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([PY, "-m", "controller.cli", *BUS, "--feedback-timeout", "20",
                             *extra], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def plant(*extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([PY, "-m", "plant_emulator.cli", *BUS, *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def stale_fault_from_log(log_dir: str) -> tuple[int, float, float]:
    """From the controller's own per-cycle log: cycles from the last fresh feedback to the
    last FAULT onset (the plant's death; a stall fault recovered earlier comes before it),
    the feedback's age then [us], and how late the cycle that read that feedback read it
    (its wake lateness plus its read) [us]: the frame may have arrived as late as that."""
    csv = Path(log_dir) / "controller_timing.csv"
    header = csv.read_text().split("\n", 1)[0].split(",")
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    state, fresh = data[:, header.index("state")], data[:, header.index("feedback_counter")]
    faulted = state == int(State.FAULT)
    fault = int(np.nonzero(faulted[1:] & ~faulted[:-1])[0][-1] + 1)
    last_fresh = int(np.nonzero(fresh[:fault] >= 0)[0][-1])
    late = data[last_fresh, header.index("lateness_us")] + data[last_fresh,
                                                                 header.index("read_us")]
    return fault - last_fresh, float(data[fault, header.index("feedback_age_us")]), float(late)


def periods_until_watchdog(log_dir: str) -> tuple[int, int]:
    """From the killed plant's own per-period log: plant periods (its ``step``, locked to
    the wall clock) between the last new torque frame (a new latency sample) and the watchdog
    trip that followed the controller's death, and how many of them the plant itself could
    not run (a stall of its own: it checks its watchdog only when it runs)."""
    csv = recover_partial(Path(log_dir) / f"plant_trace{PARTIAL_SUFFIX}")
    assert csv is not None
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    header = csv.read_text().split("\n", 1)[0].split(",")
    wd, lat = data[:, header.index("watchdog")], data[:, header.index("latency_us")]
    step = data[:, header.index("step")]
    # live = the first torque frame arrived (a latency sample): a plant started before its
    # controller could talk trips once at start-up, before any command
    live = int(np.nonzero(np.isfinite(lat))[0][0])
    onsets = [int(k) + 1 for k in np.nonzero((wd[live + 1:] == 1) & (wd[live:-1] == 0))[0]
              + live]
    # the trip after the kill lasts until a new controller runs (seconds); a trip from a
    # stall of the live controller ends with its next frame: take the longest
    def tripped_for(k: int) -> float:
        ends = np.nonzero(wd[k:] == 0)[0]
        return (step[k + int(ends[0])] if len(ends) else step[-1]) - step[k]
    trip = max(onsets, key=tripped_for)
    changed = np.nonzero(lat[1:trip] != lat[: trip - 1])[0]
    last_valid = int(changed[-1] + 1)
    periods = int(step[trip] - step[last_valid])
    return periods, periods - (trip - last_valid)


def main() -> None:
    w = Watch()
    out: dict[str, Any] = {}
    first_controller_log = tempfile.mkdtemp(prefix="uwarm-kill-")
    c = controller("--enable-on-start", "--run-dir", first_controller_log)
    first_plant_log = tempfile.mkdtemp(prefix="uwarm-kill-")
    p = plant("--run-dir", first_plant_log)
    op_enable = lambda: w.op.send(OpCommand.ENABLE)  # noqa: E731
    w.active_for(200, "200 torque frames while ACTIVE (enabled on start)", op_enable)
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
    cli_enable = lambda: subprocess.run(  # noqa: E731 - as a user would: the operator CLI
        # exit 1 when refused (FEEDBACK_NOT_FRESH while the host stalls): the loop retries
        [PY, "-m", "uwarm_hil.cli", "operator", "enable", *BUS], check=False,
        capture_output=True)
    # the plant's trip latched, and the new controller's epoch is a change within the
    # plant's run (its fault bit): an ENABLE alone revives nothing (the controller goes
    # ACTIVE and at once FAULT PLANT_FAULT on that bit; the plant applies no torque)
    seen = w.state_at
    cli_enable()
    w.mark()
    w.until(lambda s=seen: w.fb_count >= 200 and w.state_at > s + 0.05,
            "200 encoder frames and a status after the ENABLE alone")
    out["plant_latched_after_enable_alone"] = w.fb.watchdog_tripped
    out["plant_fault_bit_after_enable_alone"] = w.fb.plant_fault  # the epoch change
    out["controller_after_enable_alone"] = [w.state.name if w.state else None, w.fault]
    # the legit restart's recovery: DISABLE (the enable bit drops), RESET, a fresh ENABLE
    w.op.send(OpCommand.DISABLE)
    w.until(lambda: w.state != State.ACTIVE, "not ACTIVE after DISABLE")
    seen = w.fb_at
    w.op.send(OpCommand.RESET)
    w.until(lambda s=seen: w.fb_at > s + 0.05 and w.state == State.READY
            and not w.fb.plant_fault, "READY, and the plant's fault bit clear, after RESET")
    out["enable_attempts_after_reset"] = w.enable(cli_enable)
    w.mark()
    w.until(lambda: w.fb_count > 0 and not w.fb.watchdog_tripped, "plant watchdog cleared")
    out["plant_watchdog_cleared"] = True
    w.active_for(200, "torque again while ACTIVE", op_enable)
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
    # the new plant's epoch is a change within the controller's run: RESET first
    seen = w.state_at
    w.op.send(OpCommand.RESET)
    w.until(lambda s=seen: w.state_at > s and w.state == State.READY, "READY after RESET")
    out["enable_attempts_after_plant_restart"] = w.enable(op_enable)
    for proc in (c, p):
        proc.send_signal(signal.SIGTERM)
    out["exit_codes"] = [proc.wait(timeout=PATIENCE_S) for proc in (c, p)]
    out["stall_faults_recovered"] = w.stall_faults
    out["plant_periods_until_watchdog"], out["plant_periods_skipped_meanwhile"] = \
        periods_until_watchdog(first_plant_log)
    cycles, age, late = stale_fault_from_log(second_controller_log)
    out["controller_cycles_until_fault"], out["feedback_age_at_fault_us"] = cycles, age
    out["last_feedback_read_late_us"] = late
    second = json.loads((Path(second_controller_log) / "controller_summary.json").read_text())
    out["controller_epoch_changes"] = second["frames"]["epoch_changes"]
    w.bus.shutdown()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
