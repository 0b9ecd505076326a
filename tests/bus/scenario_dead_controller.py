"""A dead controller impersonated, from an attacker's process on the isolated bus (issue 27
finding 2).  ``scenario_dead_controller.py TRIALS``; prints one JSON object.

Classic profile, operator key configured (both nodes and the operator tool read it).  Each
trial: the pair ACTIVE, then SIGKILL of the controller and one attack, +N m on joint 1 (a
pair of values of its own per attack, so the plant's own trace tells whose torque it applied):

(a) ``seamless``: the attacker, who has followed the stream, continues it at once (freshness
    = the last one seen + one per millisecond since): within the watchdog, nothing on an
    unkeyed classic bus tells it from the controller;
(b) ``late``: the same, 2 s after the kill (the plant's watchdog has tripped and latched);
(c) ``blind``: an attacker that never saw the stream: 40 junk frames on TORQUE_COMMAND (the
    plant's receiver drops its sync after 32 failures), 3 forged CONTROLLER_CHALLENGE frames
    with its own epoch, then its own stream.

Then the legit restart: a new controller, the operator's authenticated RESET and ENABLE (the
CLI, verified verdicts), until the plant applies torque again.  Every wait is for a state on
the bus; the timeouts only keep a broken build from hanging.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))
from scenario_attacks import Attacker, current_freshness, node, operator  # noqa: E402
from scenario_support import host_exit, operator_key_file  # noqa: E402

from uwarm_common.frames import make_challenge_frame, make_torque_frame  # noqa: E402
from uwarm_common.protocol import State  # noqa: E402

SPOOF_FRAMES = 2000  # 2 s at 1 kHz
TRIES = 12


def spoof(a: Attacker, tau: tuple[float, float], freshness: int | None) -> int:
    """SPOOF_FRAMES torque frames at 1 kHz: continuing the seen stream (``freshness`` None:
    the genuine one's, kept in step with the clock), or the attacker's own."""
    tq = a.streams.torque_id
    sent, start = 0, time.monotonic()
    # one frame per period from where the stream would be now, as the controller would
    base = freshness if freshness is not None else \
        current_freshness(a.streams.rx_torque, a.torque_at) + 1
    while sent < SPOOF_FRAMES:
        fv = base + sent
        a.send(tq, make_torque_frame(a.codec, 0, tau[0], tau[1], True, freshness=fv))
        sent += 1
        a.pump(0.0)
        pause = start + sent * 0.001 - time.monotonic()
        if pause > 0:
            time.sleep(pause)
    return sent


def blind(a: Attacker, tau: tuple[float, float]) -> int:
    tq = a.streams.torque_id
    for k in range(40):
        a.send(tq, bytes((k * 37 + i) & 0xFF for i in range(8)))
        time.sleep(0.0005)
    epoch = int.from_bytes(os.urandom(2), "little")
    challenge = a.codec["CONTROLLER_CHALLENGE"].frame_id
    for k in range(3):
        a.send(challenge, make_challenge_frame(a.codec, "CONTROLLER_CHALLENGE", k, epoch))
        time.sleep(0.002)
    return spoof(a, tau, epoch << a.codec["TORQUE_COMMAND"].counter_width)


def revive(a: Attacker, work: Path, k: int, out: list[str]) -> Any:
    """The legit restart: a new controller, then authenticated RESET and ENABLE until ACTIVE
    with the plant applying torque (its watchdog bit clear)."""
    a.state = None
    ctrl = node("controller.cli", str(work / f"c{k}"), "--feedback-timeout", "50")
    a.until(lambda: a.state is not None, "the restarted controller's status")
    for _ in range(TRIES):
        out.append(operator(a, "reset"))
        a.next_status(3)
        a.active_seen = False
        out.append(operator(a, "enable"))
        a.next_status(3)
        if a.state == State.ACTIVE:
            seen = a.feedback_at
            a.until(lambda s=seen: a.feedback_at > s + 0.1, "feedback after ENABLE")
            if not a.streams.feedback.watchdog_tripped:
                return ctrl
    # the legit restart is refused only while the host keeps stalling the new pair
    host_exit(f"not revived after {TRIES} tries: {out[-6:]}")


def main() -> None:
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    work = Path(tempfile.mkdtemp(prefix="uwarm-dead-"))
    os.environ["UWARM_KEY_FILE"] = str(operator_key_file(work)[1])  # nodes and tools alike
    a = Attacker()
    a.recording = False
    plant = node("plant_emulator.cli", str(work / "p"), "--watchdog-ms", "50")
    ctrl = node("controller.cli", str(work / "c0"), "--enable-on-start", "--feedback-timeout",
                "50")
    a.until(lambda: a.state == State.ACTIVE, "ACTIVE")
    attacks: list[dict[str, Any]] = []
    operator_lines: list[str] = []
    k = 0
    for trial in range(trials):
        for kind in ("seamless", "late", "blind"):
            k += 1
            # this attack's own pair: a genuine torque matches both only by chance (one
            # joint alone did, twice, while a degraded loop swept through 20.3 N m)
            tau = (round(20.0 + 0.1 * k, 3), round(-7.0 - 0.1 * k, 3))
            a.until(lambda: a.streams.rx_torque.freshness >= 0 and a.state == State.ACTIVE,
                    "the torque stream followed, controller ACTIVE")
            ctrl.send_signal(signal.SIGKILL)
            ctrl.wait()
            killed = time.monotonic()
            if kind == "seamless":
                sent = spoof(a, tau, None)
            elif kind == "late":
                a.until(lambda t=killed: time.monotonic() - t >= 2.0, "2 s after the kill")
                sent = spoof(a, tau, None)
            else:
                a.until(lambda: a.streams.feedback.watchdog_tripped, "the watchdog bit")
                sent = blind(a, tau)
            seen = a.feedback_at  # the controller is dead: the plant's frames tell
            a.until(lambda s=seen: a.feedback_at > s + 0.03, "the plant's frames after it")
            attacks.append({"trial": trial, "kind": kind, "tau": tau, "sent": sent,
                            "watchdog_bit_after": a.streams.feedback.watchdog_tripped,
                            "plant_fault_bit_after": a.streams.feedback.plant_fault})
            ctrl = revive(a, work, k, operator_lines)
    for proc in (ctrl, plant):
        proc.send_signal(signal.SIGTERM)
    exits = [proc.wait(timeout=60) for proc in (ctrl, plant)]
    a.bus.shutdown()
    summary = json.loads((work / "p" / "plant_summary.json").read_text())
    trace = (work / "p" / "plant_trace.csv").read_text().splitlines()
    head = trace[0].split(",")
    i1, i2 = head.index("tau1"), head.index("tau2")
    applied: dict[tuple[float, float], int] = {}
    for line in trace[1:]:
        cols = line.split(",")
        pair = (round(float(cols[i1]), 2), round(float(cols[i2]), 2))
        applied[pair] = applied.get(pair, 0) + 1
    for attack in attacks:
        attack["periods_applied"] = applied.get(
            (round(attack["tau"][0], 2), round(attack["tau"][1], 2)), 0)
    print(json.dumps({"attacks": attacks, "exit_codes": exits, "work": str(work),
                      "plant": {key: summary[key] for key in (
                          "watchdog_trips", "epoch_changes", "bus_conflicts_latched",
                          "watchdog_latched_s")},
                      "operator_lines": operator_lines[-8:]}))


if __name__ == "__main__":
    main()
