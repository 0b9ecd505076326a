"""The controller cycle's own cost on a fake clock: reproducible on a noisy host.

The real controller node and DBC-profile I/O on a scripted bus (no socket, no real time):
each cycle the paper plant, advanced with the torque the node sent, hands the node its
ENCODER_FEEDBACK (PLANT_CHALLENGE every 10), and the node runs read -> update -> write ->
record -> after as the runner would, with the clock advanced by a fixed step per piece.
Every run of the same build computes exactly the same cycles, so two builds compare by:

- ``--repeat R``: the per-piece minimum of R passes' medians of thread CPU time (what
  is left when the host's noise is taken out, hot caches);
- instruction counts under ``valgrind --tool=cachegrind --cache-sim=no``, with
  ``--cycles N1`` and ``--cycles N2``: (I refs(N2) - I refs(N1)) / (N2 - N1) per cycle,
  start-up and imports cancelled.

  python tools/cycle_cost.py [--cycles N] [--repeat R] [--trace FILE]

``--trace`` writes the torques of every cycle (repr of the floats): two builds that
claim bit-identical laws must write the same file.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import can

from controller.config import load_controller_config
from controller.node import ControllerNode
from plant_emulator.physics.arm import Plant, PlantConfig
from uwarm_common.codec import load_codec
from uwarm_common.frames import FeedbackFrames, JointFeedback, make_challenge_frame
from uwarm_common.port import BusPort
from uwarm_common.protocol import State, bound_transmitter
from uwarm_common.runner import CycleTimes
from uwarm_common.timing import RealtimeConfig

ROOT = Path(__file__).resolve().parents[1]
P = 1_000_000  # 1 kHz
WARMUP = 300  # cycles before the timed ones (ENABLE, the observer's start)


class ScriptedBus:
    """Frames handed out once the fake clock reaches their arrival stamp."""

    def __init__(self, clock: list[int]) -> None:
        self.clock = clock
        self.queue: list[can.Message] = []
        self.sent = 0

    def recv(self, timeout: float = 0.0) -> can.Message | None:
        if self.queue and self.queue[0].timestamp <= self.clock[0]:
            return self.queue.pop(0)
        return None

    def send(self, msg: can.Message) -> None:
        self.sent += 1

    def put(self, frame_id: int, data: bytes | bytearray, arrival_ns: int) -> None:
        m = can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=False)
        m.timestamp = float(arrival_ns)  # read back exactly by the patched arrival_ns
        self.queue.append(m)


def run(cycles: int, trace: list[str] | None = None, node_off: bool = False
        ) -> dict[str, list[int]]:
    """Per-piece thread CPU times [ns] of the cycles after the warm-up.  ``node_off``: the
    plant and the frames only (the count to subtract from a run's to get the node's)."""
    codec = load_codec()
    clock = [10_000 * P]
    BusPort.arrival_ns = lambda self, msg: int(msg.timestamp)  # type: ignore[method-assign]
    cfg = load_controller_config(ROOT / "configs" / "operating-point.toml")
    cfg = replace(cfg, enable_on_start=True, realtime=RealtimeConfig(enabled=False))
    bus = ScriptedBus(clock)
    node = ControllerNode(cfg, bus, codec, clock=lambda: clock[0])  # type: ignore[arg-type]
    plant = Plant(PlantConfig(model="paper"), node.hw.counts_per_rev)
    stream = bound_transmitter(codec, "ENCODER_FEEDBACK", 0x2BAD << 4)
    frames = FeedbackFrames(codec)
    frames.tx = stream
    fb_id, ch_id = codec["ENCODER_FEEDBACK"].frame_id, codec["PLANT_CHALLENGE"].frame_id
    fb, c, tau = JointFeedback(), CycleTimes(), (0.0, 0.0)
    out: dict[str, list[int]] = {k: [] for k in ("read", "update", "write", "record", "exec")}
    tick = time.thread_time_ns
    for k in range(WARMUP + cycles):
        now = 10_000 * P + k * P + node.phase_ns
        plant.advance(*tau)
        if k % 10 == 0:
            bus.put(ch_id, make_challenge_frame(codec, "PLANT_CHALLENGE", k // 10 % 16,
                                                stream.epoch), now - 500_000)
        fb.counts1, fb.counts2 = plant.encoder_counts()
        bus.put(fb_id, frames.pack(fb), now - 300_000)
        clock[0] = c.deadline = c.wake = now
        if node_off:
            bus.queue.clear()
            continue
        t0 = tick()
        node.read(now)
        t1 = tick()
        clock[0] = c.read_done = now + 20_000
        node.update(clock[0])
        t2 = tick()
        clock[0] = c.update_done = now + 40_000
        node.write(clock[0])
        t3 = tick()
        clock[0] = c.write_done = now + 60_000
        node.record(c)
        node.after(clock[0])
        t4 = tick()
        node.runner.cycles += 1
        cmd = node.hw.torque  # type: ignore[attr-defined]
        tau = (cmd.tau1, cmd.tau2) if cmd.enable else (0.0, 0.0)
        if trace is not None:
            trace.append(f"{k} {int(node.sup.state)} {tau[0]!r} {tau[1]!r}")
        if k >= WARMUP:
            out["read"].append(t1 - t0)
            out["update"].append(t2 - t1)
            out["write"].append(t3 - t2)
            out["record"].append(t4 - t3)
            out["exec"].append(t3 - t0)
    if not node_off and node.sup.state != State.ACTIVE:
        raise SystemExit(f"the script did not stay ACTIVE: {node.sup.state.name}, "
                         f"fault {node.sup.fault.name}")
    return out


def _median(v: list[int]) -> float:
    s = sorted(v)
    return s[len(s) // 2] / 1000.0 if s else float("nan")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cycles", type=int, default=2000)
    p.add_argument("--repeat", type=int, default=1, help="passes; the minimum of medians")
    p.add_argument("--trace", type=Path, help="write each cycle's state and torques here")
    p.add_argument("--node-off", action="store_true",
                   help="the scripted plant and frames only (subtract from a run's count)")
    a = p.parse_args(argv)
    best: dict[str, float] = {}
    for i in range(a.repeat):
        trace: list[str] | None = [] if a.trace and i == 0 else None
        t = run(a.cycles, trace, a.node_off)
        if trace is not None:
            a.trace.write_text("\n".join(trace) + "\n")
        for k, v in t.items():
            m = _median(v)
            best[k] = min(best.get(k, m), m)
    print(" ".join(f"{k} {v:.2f}" for k, v in best.items()) + " (us, thread CPU, "
          f"min of {a.repeat} medians of {a.cycles} cycles)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
