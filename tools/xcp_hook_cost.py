"""What the XCP slave costs the controller's loop (issue 24), in process, lockstep pairs on
virtual CAN: the hook's own time per cycle (``XcpLink.cycle``, after the torque frame), and
the whole pair's time per cycle with the hook attached and idle vs. without it (A/B
interleaved, ratio of medians: a shared host's noise hits both alike).

    .venv/bin/python tools/xcp_hook_cost.py [--cycles 4000] [--rounds 5]

Cases: idle (attached, nothing asked); DAQ of cycle + q1 + q2 every cycle (3 DTOs); DAQ of 8
signals every cycle (8 DTOs: over the bus budget on the project's 1 Mbit/s CAN, measured
here with the budget lifted); SHORT_UPLOAD of q1 at 100 Hz (one command every 10 cycles).
"""

from __future__ import annotations

import argparse
import statistics
import struct
import sys
import time
import uuid
from dataclasses import replace
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controller.config import ControllerConfig  # noqa: E402
from controller.node import ControllerNode  # noqa: E402
from controller.xcp.link import DEFAULT_IDS, attach  # noqa: E402
from controller.xcp.memory import measurement_address  # noqa: E402
from plant_emulator.lockstep import LockstepFace  # noqa: E402
from plant_emulator.node import PlantNode, PlantNodeConfig  # noqa: E402
from uwarm_common.bus import open_bus  # noqa: E402
from uwarm_common.codec import load_codec  # noqa: E402
from uwarm_hil.simulation.inprocess import NO_RT  # noqa: E402

CODEC = load_codec()
EIGHT = ("q1", "q2", "e1", "e2", "s1", "s2", "tau1", "tau2")


class Pair:
    def __init__(self, xcp: bool) -> None:
        ch = uuid.uuid4().hex
        ctrl = replace(ControllerConfig(), lockstep=True, enable_on_start=True, realtime=NO_RT)
        self.ctrl = ControllerNode(ctrl, open_bus(interface="virtual", channel=ch), CODEC)
        self.plant = PlantNode(PlantNodeConfig(lockstep=True, duration_s=600.0,
                                               realtime=NO_RT),
                               open_bus(interface="virtual", channel=ch), CODEC)
        self.link = attach(self.ctrl, CODEC, DEFAULT_IDS, None) if xcp else None
        self.master = open_bus(interface="virtual", channel=ch)
        self.face = LockstepFace(self.plant)
        self.face.begin()
        self.ctrl.begin()
        self.hook_ns: list[int] = []
        if self.link is not None:
            inner = self.link.cycle

            def timed() -> None:
                t0 = time.perf_counter_ns()
                inner()
                self.hook_ns.append(time.perf_counter_ns() - t0)
            self.link.cycle = timed  # type: ignore[method-assign]

    def step(self) -> None:
        self.plant.runner.lockstep_poll(self.face, 0.0)
        self.ctrl.runner.lockstep_poll(self.ctrl, 0.0)
        while self.master.recv(0.0) is not None:
            pass

    def send(self, packet: bytes) -> None:
        self.master.send(can.Message(arbitration_id=DEFAULT_IDS[0], data=packet,
                                     is_extended_id=False))
        before = self.link.slave.commands if self.link else 0
        while self.link is not None and self.link.slave.commands == before:
            self.step()

    def daq(self, names: tuple[str, ...]) -> None:
        assert self.link is not None
        self.link.slave.daq.budget_bits_per_s = 1e12  # measuring cost, not the bus
        self.send(bytes((0xFF, 0)))
        self.send(bytes((0xD6,)))
        self.send(bytes((0xD5, 0, 1, 0)))
        self.send(bytes((0xD4, 0, 0, 0, len(names))))
        for odt in range(len(names)):
            self.send(bytes((0xD3, 0, 0, 0, odt, 1)))
        for odt, name in enumerate(names):
            self.send(bytes((0xE2, 0, 0, 0, odt, 0)))
            self.send(bytes((0xE1, 0xFF, 4, 0)) + struct.pack("<I", measurement_address(name)))
        self.send(bytes((0xE0, 0, 0, 0, 0, 0, 1, 0)))
        self.send(bytes((0xDE, 1, 0, 0)))

    def close(self) -> None:
        for bus in (self.ctrl.bus, self.plant.bus, self.master):
            bus.shutdown()


def per_cycle_ns(pair: Pair, cycles: int, poll_every: int = 0) -> float:
    start_cycles = pair.ctrl.runner.cycles
    q1 = struct.pack("<I", measurement_address("q1"))
    t0 = time.perf_counter_ns()
    while pair.ctrl.runner.cycles - start_cycles < cycles:
        if poll_every and pair.ctrl.runner.cycles % poll_every == 0:
            pair.master.send(can.Message(arbitration_id=DEFAULT_IDS[0], data=bytes(
                (0xF4, 4, 0, 0)) + q1, is_extended_id=False))
        pair.step()
    return (time.perf_counter_ns() - t0) / cycles


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=4000)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    rows = []
    for label, names, poll in (("idle", (), 0), ("DAQ cycle+q1+q2 @1 kHz", ("cycle", "q1", "q2"),
                                                 0),
                               ("DAQ 8 signals @1 kHz", EIGHT, 0),
                               ("SHORT_UPLOAD @100 Hz", (), 10)):
        hook, with_, without = [], [], []
        for _ in range(args.rounds):
            a, b = Pair(xcp=True), Pair(xcp=False)
            if names:
                a.daq(names)
            elif poll:
                a.send(bytes((0xFF, 0)))
            a.run_warm = per_cycle_ns(a, 200, poll)  # type: ignore[attr-defined]
            per_cycle_ns(b, 200)
            a.hook_ns.clear()
            with_.append(per_cycle_ns(a, args.cycles, poll))
            without.append(per_cycle_ns(b, args.cycles))
            hook += a.hook_ns
            a.close()
            b.close()
        hook.sort()
        rows.append((label, statistics.median(hook) / 1e3, hook[int(0.99 * len(hook))] / 1e3,
                     statistics.median(with_) / 1e3, statistics.median(without) / 1e3))
    print(f"{'case':26s} {'hook p50 us':>11s} {'hook p99 us':>11s} {'pair us/cycle':>13s} "
          f"{'no xcp':>8s} {'ratio':>6s}")
    for label, p50, p99, w, wo in rows:
        print(f"{label:26s} {p50:11.2f} {p99:11.2f} {w:13.1f} {wo:8.1f} {w / wo:6.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
