"""The controller cycle's pieces on the real loopback bus, in one process, no real time.

The real controller node and DBC-profile I/O on a udp_multicast socket, a scripted plant on a
second socket of the same bus: each cycle the plant (the demo's arm, advanced with the torque
the node sent) sends its ENCODER_FEEDBACK (PLANT_CHALLENGE and PLANT_STATUS every 10), then
the node runs read -> update -> write -> record -> after as the runner would.  Prints the
medians of read / update / write / exec from the node's own timing log, and, with
``--profile``, where read and write spend their time (cProfile, sorted by own time).

Inside the isolated namespace only (udp_multicast):

  uwarm-hil isolated -- .venv/bin/python tools/cycle_bench.py [--cycles N] [--profile]

Ratios between two builds measured in one sitting are what to quote: this host is shared.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from controller.config import load_controller_config
from controller.node import ControllerNode
from plant_emulator.physics.arm import Plant, PlantConfig
from uwarm_common.bus import open_bus
from uwarm_common.codec import load_codec
from uwarm_common.frames import make_challenge_frame
from uwarm_common.netns import prepare_loopback
from uwarm_common.port import message_for
from uwarm_common.protocol import State, bound_transmitter
from uwarm_common.runner import CycleTimes
from uwarm_common.streams import FeedbackFrames, JointFeedback
from uwarm_common.timing import RealtimeConfig, now_ns, sleep_until
from uwarm_common.udp_wire import UdpWire

ROOT = Path(__file__).resolve().parents[1]
_WIRE_OF = UdpWire.of
P = 1_000_000  # 1 kHz


PIECES = ("hw.read", "hw.port.recv", "hw.handle", "hw.rx_feedback.accept",
          "hw.feedback_frames.unpack", "hw.sampler.sample", "stalls.wake", "sup.step",
          "core.from_counts", "hw.write", "hw.write_torque", "hw.torque_frames.pack",
          "hw._send_torque", "hw.own_torque.sent", "hw.torque_log.append", "hw.write_status")


class Pieces:
    """Per-call time of chosen methods of the live node (a wrapper each: ~0.2 us)."""

    def __init__(self, node: ControllerNode, names: tuple[str, ...]) -> None:
        self.times: dict[str, list[int]] = {}
        for name in names:
            *path, attr = name.split(".")
            obj: object = node
            for part in path:
                obj = getattr(obj, part)
            self.times[name] = times = []
            setattr(obj, attr, self._timed(getattr(obj, attr), times))
        self.on = False

    def _timed(self, fn, times):  # type: ignore[no-untyped-def]
        def timed(*args, **kwargs):  # type: ignore[no-untyped-def]
            t0 = now_ns()
            r = fn(*args, **kwargs)
            if self.on:
                times.append(now_ns() - t0)
            return r
        return timed

    def report(self, cycles: int) -> None:
        for name, t in self.times.items():
            if t:
                print(f"  {name:28s} calls/cycle {len(t) / cycles:5.2f}  median "
                      f"{np.median(t) / 1000:6.1f} us  mean {np.mean(t) / 1000:6.1f} us")


def run(cycles: int, profile: bool, pieces: bool = False, fast: bool = True,
        pace: bool = True) -> dict[str, object]:
    """One sitting; ``fast=False``: python-can's own receive and send (no ``UdpWire``)."""
    prepare_loopback()
    UdpWire.of = _WIRE_OF if fast else (lambda bus: None)  # type: ignore[method-assign]
    codec = load_codec()
    cfg = load_controller_config(ROOT / "configs" / "operating-point.toml")
    cfg = replace(cfg, enable_on_start=True, realtime=RealtimeConfig(enabled=False))
    node_bus = open_bus({"interface": "udp_multicast"})
    plant_bus = open_bus({"interface": "udp_multicast"})
    node = ControllerNode(cfg, node_bus, codec)
    plant = Plant(PlantConfig(), node.hw.counts_per_rev)  # the demo's arm
    frames = FeedbackFrames(codec)
    frames.tx = stream = bound_transmitter(codec, "ENCODER_FEEDBACK")
    fb_msg = message_for(codec["ENCODER_FEEDBACK"].frame_id, codec["ENCODER_FEEDBACK"].length)
    ch_msg = message_for(codec["PLANT_CHALLENGE"].frame_id, 8)
    fb = JointFeedback()
    c = CycleTimes()
    prof = cProfile.Profile() if profile else None
    timed = Pieces(node, PIECES) if pieces else None
    node.hw.activate()
    deadline = now_ns()
    for k in range(cycles):
        cmd = node.hw.torque  # type: ignore[attr-defined]
        plant.advance(*((cmd.tau1, cmd.tau2) if cmd.enable else (0.0, 0.0)))
        if k % 10 == 0:
            ch_msg.data[:] = make_challenge_frame(codec, "PLANT_CHALLENGE", k // 10 % 16,
                                                  stream.epoch)
            plant_bus.send(ch_msg)
        fb.counts1, fb.counts2 = plant.encoder_counts()
        fb_msg.data[:] = frames.pack(fb)
        plant_bus.send(fb_msg)
        while plant_bus.recv(0.0) is not None:  # the plant's own socket: keep it empty
            pass
        deadline += P
        if pace:
            sleep_until(deadline)  # paced at 1 kHz: the plant's frame is 0-1 ms old
        if prof is not None:
            prof.enable()
        if timed is not None:
            timed.on = k >= cycles // 5
        c.deadline, c.wake = deadline, now_ns()
        node.read(c.wake)
        c.read_done = now_ns()
        node.update(c.read_done)
        c.update_done = now_ns()
        node.write(c.update_done)
        c.write_done = now_ns()
        if prof is not None:
            prof.disable()
        if timed is not None:
            timed.on = False
        node.record(c)
        node.after(c.write_done)
        node.runner.cycles += 1
    col = node.timing.column
    active = col("state") == State.ACTIVE
    active[:min(500, cycles // 5)] = False  # the start: ENABLE, the first samples
    out: dict[str, object] = {k: float(np.median(col(f"{k}_us")[active]))
                              for k in ("read", "update", "write", "exec")}
    out["active"] = int(active.sum())
    out["accepted"] = node.hw.rx_feedback.accepted  # type: ignore[attr-defined]
    out["state"] = node.sup.state.name  # type: ignore[assignment]
    out["fault"] = node.sup.fault.name  # type: ignore[assignment]
    if timed is not None:
        timed.report(cycles - cycles // 5)
    if prof is not None:
        pstats.Stats(prof).sort_stats("tottime").print_stats(25)
    node_bus.shutdown()
    plant_bus.shutdown()
    return out


def compare(pairs: int, cycles: int) -> None:
    """A (this build) against B (python-can's receive and send), A B A B ...: the ratio of
    each pair's medians, so that the host's drift cancels."""
    keys = ("read", "update", "write", "exec")
    ratios: dict[str, list[float]] = {k: [] for k in keys}
    for i in range(pairs):
        a, b = run(cycles, False, fast=True), run(cycles, False, fast=False)
        if not (a["active"] and b["active"]):
            print(f"pair {i}: no ACTIVE cycles (A {a['fault']}, B {b['fault']})")
            continue
        for k in keys:
            ratios[k].append(float(a[k]) / float(b[k]))  # type: ignore[arg-type]
        print(f"pair {i}: A " + " ".join(f"{k} {a[k]:.1f}" for k in keys)
              + f" ({a['active']} active) | B " + " ".join(f"{k} {b[k]:.1f}" for k in keys)
              + f" ({b['active']} active)", flush=True)
    print("A/B median (min-max): " + ", ".join(
        f"{k} {np.median(v):.2f} ({min(v):.2f}-{max(v):.2f})" for k, v in ratios.items()))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cycles", type=int, default=3000)
    p.add_argument("--profile", action="store_true", help="cProfile read + update + write")
    p.add_argument("--pieces", action="store_true", help="per-call time of the pieces")
    p.add_argument("--no-pace", action="store_true",
                   help="cycles back to back (warm caches) instead of at 1 kHz")
    p.add_argument("--compare", type=int, metavar="PAIRS",
                   help="A/B against python-can's own receive and send, PAIRS times")
    a = p.parse_args(argv)
    if a.compare:
        compare(a.compare, a.cycles)
        return 0
    r = run(a.cycles, a.profile, a.pieces, pace=not a.no_pace)
    print(" ".join(f"{k} {v:.1f}" if isinstance(v, float) else f"{k} {v}"
                   for k, v in r.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
