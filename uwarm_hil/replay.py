"""``uwarm-hil replay RUN/bus.log``: a run rebuilt from its frames alone.

Decodes the candump log with the DBC codec (CRC and counters checked, rejects counted; a
CiA 402 run's PDOs with ``dbc/uwarm_cia402_pdo.dbc``, see ``replay_cia402``; a secured CAN FD
run's streams with ``dbc/uwarm_fd_secoc.dbc``, their MACs verified given the key, see
``replay_fd``) into
the joint angles the plant reported, the torques the controller commanded, and the
encoder -> torque latency as the bus saw it (torque frame time minus the time of the encoder
frame it echoes).  With ``--rerun`` the controller runs open loop against the recorded
feedback, with the run's law or another (``--law``), and the new torques are compared with
the recorded ones: a law change checked offline, no plant and no bus needed.  A real-time
run's periods between samples come from the log's frame times, as the controller counts
them from arrival times; the command latency its model observer was told is not in the log
(the re-run uses none), so there the re-run is close, not bit-exact.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import ControllerConfig
from controller.contract import SampleMaker, Sampling
from controller.core import ControllerCore
from controller.laws import LAWS
from uwarm_common.cia402_pdo import SYNC_OVERFLOW
from uwarm_common.cli_support import add_version
from uwarm_common.codec import Codec, Status, load_codec
from uwarm_common.config import build
from uwarm_common.frames import JointFeedback
from uwarm_common.observer import StreamObserver
from uwarm_common.runlog import write_json
from uwarm_common.secoc import KeyFileError
from uwarm_common.timing import percentiles
from uwarm_hil.buslog import messages_in_stamp_order
from uwarm_hil.outdir import writable_folder
from uwarm_hil.replay_cia402 import is_cia402_log, read_cia402_log
from uwarm_hil.replay_fd import (
    LogClock,
    frame_check,
    is_secured_log,
    replay_key,
    secured_codec,
)

# lagging, fault: the plant's bits as its frame carried them (the Sample the node made)
FEEDBACK_COLUMNS = ("t", "counter", "counts1", "counts2", "q1", "q2", "watchdog", "lagging",
                    "fault")
TORQUE_COLUMNS = ("t", "counter", "echo", "tau1", "tau2", "enable", "latency_us",
                  "feedback_row")


@dataclass
class Replay:
    feedback: np.ndarray  # FEEDBACK_COLUMNS
    torque: np.ndarray  # TORQUE_COLUMNS
    rejected: dict[str, int]
    frames: int
    counts_per_rev: int
    counter_modulus: int  # of Encoder_Counter, from the DBC


def read_log(path: str | Path, codec: Codec | None = None, key: bytes | None = None
             ) -> Replay:
    """Decode a bus.log as a passive node would (the bound streams synchronised on the
    nodes' challenge frames in the log); a CiA 402 run's PDOs with the PDO DBC; a secured
    CAN FD run's streams with the secured DBC (their MACs verified when ``key`` is given)."""
    if is_cia402_log(Path(path)):
        rows_fb, rows_tq, bad, n, scaling = read_cia402_log(path)
        return Replay(np.array(rows_fb).reshape(-1, len(FEEDBACK_COLUMNS)),
                      np.array(rows_tq).reshape(-1, len(TORQUE_COLUMNS)), bad, n,
                      scaling.counts_per_rev, SYNC_OVERFLOW)
    if codec is None:
        codec = secured_codec() if is_secured_log(Path(path)) else load_codec()
    clock = LogClock()  # a secured frame's freshness is judged at its recorded time
    obs = StreamObserver(codec, key, clock)
    modulus = codec["ENCODER_FEEDBACK"].counter_modulus
    rad = 2.0 * np.pi / codec.encoder_counts_per_rev("ENCODER_FEEDBACK", "Encoder_Joint1")
    feedback: list[tuple[float, ...]] = []
    torque: list[tuple[float, ...]] = []
    sent_at = [float("nan")] * modulus
    row_of = [-1] * modulus  # latest feedback row per alive counter
    frames = 0
    for msg in messages_in_stamp_order(path):
        frames += 1
        clock.at(msg.timestamp)
        kind = obs.accept(msg)
        if kind == "feedback":
            fb = obs.feedback
            sent_at[fb.counter] = msg.timestamp
            row_of[fb.counter] = len(feedback)
            feedback.append((msg.timestamp, fb.counter, fb.counts1, fb.counts2,
                             fb.counts1 * rad, fb.counts2 * rad, fb.watchdog_tripped,
                             fb.lagging, fb.plant_fault))
        elif kind == "torque":
            tq = obs.torque
            echo = tq.echo_counter
            torque.append((msg.timestamp, tq.counter, echo, tq.tau1, tq.tau2, tq.enable,
                           (msg.timestamp - sent_at[echo]) * 1e6, row_of[echo]))
    rejected = {f"{name}:{Status(i).name}": n for name, rx in (("encoder", obs.rx_feedback),
                                                                ("torque", obs.rx_torque))
                for i, n in enumerate(rx.rejected) if n and Status(i) != Status.NOT_SYNCED}
    return Replay(np.array(feedback).reshape(-1, len(FEEDBACK_COLUMNS)),
                  np.array(torque).reshape(-1, len(TORQUE_COLUMNS)), rejected, frames,
                  codec.encoder_counts_per_rev("ENCODER_FEEDBACK", "Encoder_Joint1"), modulus)


def first_responses(r: Replay) -> np.ndarray:
    """The torque frames that answer a feedback frame for the first time (not re-sends):
    the cycles in which the controller's law stepped."""
    tq = r.torque
    if len(tq) == 0:
        return tq
    keep = np.ones(len(tq), dtype=bool)
    keep[1:] = tq[1:, 2] != tq[:-1, 2]
    return tq[keep]


def rerun(r: Replay, cfg: ControllerConfig) -> np.ndarray:
    """Open loop: the controller core on exactly the feedback frames the controller used
    (each torque frame names its feedback by the echoed counter), judged as its I/O judged
    them (``SampleMaker``: the counter steps, and in real time the frames' arrival times),
    from the first enabled torque on (a real-time run's velocity estimate follows the
    feedback before it, as the node's).  The command latency the model observer was told
    is not in the log: none.  Returns (n, 2) torques, one per enabled frame."""
    core = ControllerCore.of(cfg, r.counts_per_rev)
    samples = SampleMaker(replace(Sampling.of(cfg), command_latency_us=0.0), r.counter_modulus)
    tq = first_responses(r)
    answered = tq[tq[:, 7] >= 0]
    enabled = answered[:, 5] > 0.5
    first_on = int(np.argmax(enabled)) if enabled.any() else len(answered)
    # real time: before ENABLE the node's estimate followed the free arm, restarting after a
    # gap longer than its feedback timeout
    free = answered[:first_on] if not cfg.lockstep else answered[:0]
    gap_s = cfg.feedback_timeout_periods * cfg.period
    out = []
    last_t = float("-inf")
    fb = JointFeedback()
    for k, row in enumerate((*free, *answered[enabled])):
        frame = r.feedback[int(row[7])]
        if k < len(free) and frame[0] - last_t > gap_s:
            core.lost()
            samples.restart()
        last_t = frame[0]
        fb.counter, fb.counts1, fb.counts2 = int(row[2]), frame[2], frame[3]
        fb.arrival_ns = round(frame[0] * 1e9)
        # a lagging frame spans the periods its arrival gap says (real time), as in the node
        fb.lagging, fb.plant_fault = bool(frame[7]), bool(frame[8])
        sample = samples.sample(fb)
        if k < len(free):
            core.step(sample, False)
            continue
        if k == len(free):
            core.start()
        tau = core.step(sample, True)
        out.append((tau[0], tau[1]))
    return np.array(out).reshape(-1, 2)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="rebuild a run from its bus.log (and re-run a law on it)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_version(p)
    p.add_argument("log", help="a bus log (candump bus.log; .asc, .blf, .csv)")
    p.add_argument("--rerun", action="store_true", help="run the controller open loop on it")
    p.add_argument("--law", choices=LAWS, help="law for --rerun (default: the run's)")
    p.add_argument("--out", help="write replay.json and CSVs here (default: next to the log)")
    p.add_argument("--fd-key-file", metavar="FILE",
                   help="a secured CAN FD run's key (default $UWARM_FD_KEY_FILE): verify its "
                        "frames' MACs and freshness; without it only their E2E CRC is checked")
    p.set_defaults(func=main)


def run_config(log: Path) -> ControllerConfig:
    summary = log.parent / "controller_summary.json"
    if summary.exists():
        data = json.loads(summary.read_text()).get("config", {})
        return build(ControllerConfig, data, source=str(summary))
    return ControllerConfig()


def _unreadable(log: Path, exc: Exception) -> int:
    reason = (str(exc).splitlines() or [type(exc).__name__])[0]
    print(f"error: {log}: not a readable CAN log ({reason}); expected a bus log written by "
          "`uwarm-hil run` (candump .log, .asc, .blf or .csv)", file=sys.stderr)
    return 2


def main(args: argparse.Namespace) -> int:
    log = Path(args.log)
    if not log.is_file():
        print(f"error: {log}: no such log file; expected a bus log (bus.log, .asc, .blf, .csv)",
              file=sys.stderr)
        return 2
    out = writable_folder(args.out or log.parent, "--out" if args.out else "replay: folder")
    try:
        secured = not is_cia402_log(log) and is_secured_log(log)
        key, key_file = replay_key(args.fd_key_file, secured)
    except KeyFileError as exc:
        print(f"error: {log}: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # python-can's readers raise many types for a non-log file
        return _unreadable(log, exc)
    try:
        r = read_log(log, secured_codec() if secured else None, key)
    except Exception as exc:  # python-can's readers raise many types for a non-log file
        return _unreadable(log, exc)
    if r.frames == 0:
        print(f"error: {log}: no CAN frames in it; expected a bus log written by "
              "`uwarm-hil run`", file=sys.stderr)
        return 2
    bad_mac = sum(n for k, n in r.rejected.items() if k.endswith(":BAD_MAC"))
    if key is not None and bad_mac and not (len(r.feedback) or len(r.torque)):
        print(f"error: {log}: no secured frame verified with the key in {key_file} ({bad_mac} "
              "failed their MAC): not this run's key", file=sys.stderr)
        return 2
    first = first_responses(r)
    result: dict[str, Any] = {
        "frames": r.frames, "feedback_frames": len(r.feedback), "torque_frames": len(r.torque),
        "rejected": r.rejected,
        "latency_us_bus": percentiles(first[:, 6]) if len(first) else {"n": 0},
    }
    if secured:  # only then: a classic run's replay.json keeps its keys
        result["secured_fd"] = {"frames_checked": frame_check(key_file),
                                "mac_verified": key is not None}
    np.savetxt(out / "replay_feedback.csv", r.feedback, delimiter=",", fmt="%.17g",
               header=",".join(FEEDBACK_COLUMNS), comments="")
    np.savetxt(out / "replay_torque.csv", r.torque, delimiter=",", fmt="%.17g",
               header=",".join(TORQUE_COLUMNS), comments="")
    if args.rerun:
        cfg = run_config(log)
        if args.law:
            cfg = replace(cfg, law=replace(cfg.law, law=args.law))
        new = rerun(r, cfg)
        old = first[(first[:, 5] > 0.5) & (first[:, 7] >= 0)][:, 3:5]
        n = min(len(new), len(old))
        diff = new[:n] - old[:n]
        result["rerun"] = {"law": cfg.law.law, "steps": n,
                           "max_abs_diff_nm": float(np.abs(diff).max()) if n else None,
                           "rms_diff_nm": [float(v) for v in np.sqrt(np.mean(diff**2, axis=0))]
                           if n else None}
    write_json(out / "replay.json", result)
    print(json.dumps(result, indent=2))
    print(f"wrote {out}/replay.json, replay_feedback.csv and replay_torque.csv",
          file=sys.stderr)
    return 0
