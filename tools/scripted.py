"""The scripted controller that the walk trace and the cost tools run (``trace_cycle.py``,
``cycle_cost.py``): the real controller node and DBC-profile I/O on a bus whose frames
arrive when a fake clock reaches their stamps; the paper plant, advanced each period with
the torque the node sent, hands the node its ENCODER_FEEDBACK (its PLANT_CHALLENGE every
10) on its bound stream.  And the minimum of medians both cost tools print."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path

import can

from controller.config import load_controller_config
from controller.node import ControllerNode
from plant_emulator.physics.arm import Plant, PlantConfig
from uwarm_common.codec import Codec
from uwarm_common.frames import make_challenge_frame
from uwarm_common.port import BusPort
from uwarm_common.protocol import State, bound_transmitter
from uwarm_common.runner import CycleTimes
from uwarm_common.streams import FeedbackFrames, JointFeedback
from uwarm_common.timing import RealtimeConfig

ROOT = Path(__file__).resolve().parents[1]
P = 1_000_000  # 1 kHz
T0 = 10_000 * P  # the fake clock's start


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
        if len(self.queue) > 1 and self.queue[-2].timestamp > m.timestamp:
            self.queue.sort(key=lambda q: q.timestamp)


class Scripted:
    """The node (``node``), its bus, the plant and the cycle's times on the fake clock."""

    def __init__(self, codec: Codec) -> None:
        self.codec = codec
        self.clock = clock = [T0]
        BusPort.arrival_ns = lambda self, msg: int(msg.timestamp)  # type: ignore[method-assign]
        cfg = load_controller_config(ROOT / "configs" / "operating-point.toml")
        cfg = replace(cfg, enable_on_start=True, realtime=RealtimeConfig(enabled=False))
        self.bus = ScriptedBus(clock)
        self.node = ControllerNode(cfg, self.bus, codec,  # type: ignore[arg-type]
                                   clock=lambda: clock[0])
        self.plant = Plant(PlantConfig(model="paper"), self.node.hw.counts_per_rev)
        self.stream = bound_transmitter(codec, "ENCODER_FEEDBACK", 0x2BAD << 4)
        self.frames = FeedbackFrames(codec)
        self.frames.tx = self.stream
        self.feedback = JointFeedback()
        self.times = CycleTimes()
        self.tau = (0.0, 0.0)
        self.fb_id, self.ch_id = codec["ENCODER_FEEDBACK"].frame_id, \
            codec["PLANT_CHALLENGE"].frame_id

    def plant_period(self, k: int, now: int, feedback: bool = True) -> None:
        """Period ``k`` of the plant: the arm advanced with the last torque, its challenge
        (every 10th), its feedback frame (unless it is silent)."""
        self.plant.advance(*self.tau)
        if k % 10 == 0:
            self.bus.put(self.ch_id, make_challenge_frame(
                self.codec, "PLANT_CHALLENGE", k // 10 % 16, self.stream.epoch), now - 500_000)
        if feedback:
            fb = self.feedback
            fb.counts1, fb.counts2 = self.plant.encoder_counts()
            self.bus.put(self.fb_id, self.frames.pack(fb), now - 300_000)

    def torque_sent(self) -> tuple[float, float]:
        """The torque the node's last frame asked for (zero with the drives off)."""
        cmd = self.node.hw.torque  # type: ignore[attr-defined]
        self.tau = (cmd.tau1, cmd.tau2) if cmd.enable else (0.0, 0.0)
        return self.tau

    def check(self, want: State, what: str) -> None:
        sup = self.node.sup
        if sup.state != want:
            raise SystemExit(f"the script did not {what}: {sup.state.name}, "
                             f"fault {sup.fault.name}")


def min_of_medians(passes: Iterable[dict[str, list[int]]]) -> dict[str, float]:
    """Per piece, the minimum over the passes of its median [us] (of times in ns)."""
    best: dict[str, float] = {}
    for times in passes:
        for name, v in times.items():
            s = sorted(v)
            m = s[len(s) // 2] / 1000.0 if s else float("nan")
            best[name] = min(best.get(name, m), m)
    return best
