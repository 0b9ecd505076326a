"""A run rebuilt from its bus.log (the DBC profile; FD and CiA 402 beside), and a law re-run
open loop on its feedback."""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from controller.config import ControllerConfig
from controller.contract import SampleMaker, Sampling
from controller.core import ControllerCore
from uwarm_common.cia402_pdo import SYNC_OVERFLOW
from uwarm_common.codec import Codec, Status, load_codec
from uwarm_common.config import build
from uwarm_common.observer import StreamObserver
from uwarm_common.streams import JointFeedback
from uwarm_hil.bus.buslog import messages_in_stamp_order
from uwarm_hil.replay.cia402 import is_cia402_log, read_cia402_log
from uwarm_hil.replay.fd import (
    LogClock,
    is_secured_log,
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


def run_config(log: Path) -> ControllerConfig:
    summary = log.parent / "controller_summary.json"
    if summary.exists():
        data = json.loads(summary.read_text()).get("config", {})
        return build(ControllerConfig, data, source=str(summary))
    return ControllerConfig()
