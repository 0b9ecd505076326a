"""What the XCP slave costs the controller's loop (issue 24), in process, lockstep pairs: the
cycle's part (``XcpLink.cycle``, in ``record`` after the torque frame: the DAQ samples), the
idle part's (``XcpLink.idle``: the DTOs sent, the commands answered), and the whole pair's
time per cycle with the slave attached vs. without it (A/B interleaved in chunks of 100
cycles, ratio of the sums: a shared host's noise hits both alike).

    .venv/bin/python tools/xcp_hook_cost.py [--cycles 4000] [--rounds 5]
    uwarm-hil isolated -- .venv/bin/python tools/xcp_hook_cost.py -i udp_multicast

Cases: idle (attached, nothing asked); DAQ of cycle + q1 + q2 every cycle (3 DTOs); DAQ of 8
signals every cycle (8 DTOs: over the bus budget on the project's 1 Mbit/s CAN, measured
here with the budget lifted), with its sends in the idle part (as the node does) and, the
placement before issue 24's fix, in the cycle's hook ("sends in hook"); SHORT_UPLOAD of q1
at 100 Hz (one command every 10 cycles).  ``-i udp_multicast`` (inside an isolated
namespace only): every pair on its own port, python-can's real socket path.
"""

from __future__ import annotations

import argparse
import itertools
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


PORTS = itertools.count(43200)  # udp_multicast: one port per pair (no cross-talk)


def _bus(interface: str, channel: str, port: int) -> can.BusABC:
    if interface == "udp_multicast":
        return open_bus(interface=interface, port=port)
    return open_bus(interface=interface, channel=channel)


class Pair:
    def __init__(self, xcp: bool, interface: str = "virtual", in_hook: bool = False) -> None:
        """``in_hook``: the DTOs sent in the cycle's hook (the placement before the fix)."""
        ch, port = uuid.uuid4().hex, next(PORTS)
        ctrl = replace(ControllerConfig(), lockstep=True, enable_on_start=True, realtime=NO_RT)
        self.ctrl = ControllerNode(ctrl, _bus(interface, ch, port), CODEC)
        self.plant = PlantNode(PlantNodeConfig(lockstep=True, duration_s=600.0,
                                               realtime=NO_RT),
                               _bus(interface, ch, port), CODEC)
        self.link = attach(self.ctrl, CODEC, DEFAULT_IDS, None) if xcp else None
        self.master = _bus(interface, ch, port)
        self.face = LockstepFace(self.plant)
        self.face.begin()
        self.ctrl.begin()
        self.hook_ns: list[int] = []
        self.flush_ns = 0  # the DTOs' sends, summed (wherever they are)
        self.ctrl_ns = 0  # the controller's whole time (its lockstep polls), summed
        if self.link is not None:
            hook, daq = self.link.cycle, self.link.slave.daq
            flush = daq.flush

            def timed_flush() -> int:
                t0 = time.perf_counter_ns()
                n = flush()
                self.flush_ns += time.perf_counter_ns() - t0
                return n

            def timed_hook() -> None:
                t0 = time.perf_counter_ns()
                hook()
                if in_hook:
                    daq.flush()
                self.hook_ns.append(time.perf_counter_ns() - t0)
            daq.flush = timed_flush  # type: ignore[method-assign]
            self.link.cycle = timed_hook  # type: ignore[method-assign]

    def step(self) -> None:
        self.plant.runner.lockstep_poll(self.face, 0.0)
        t0 = time.perf_counter_ns()
        self.ctrl.runner.lockstep_poll(self.ctrl, 0.0)
        self.ctrl_ns += time.perf_counter_ns() - t0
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


CHUNK = 100  # cycles of A, then of B, and again: both see the host's same moments


def interleaved(a: Pair, b: Pair, cycles: int, poll: int) -> tuple[float, float]:
    """Per-cycle ns of ``a`` and ``b``, run in alternating chunks."""
    ta = tb = 0.0
    for _ in range(max(1, cycles // CHUNK)):
        ta += per_cycle_ns(a, CHUNK, poll)
        tb += per_cycle_ns(b, CHUNK)
    n = max(1, cycles // CHUNK)
    return ta / n, tb / n


CASES = (("idle", (), 0, False), ("DAQ cycle+q1+q2 @1 kHz", ("cycle", "q1", "q2"), 0, False),
         ("DAQ 8 signals @1 kHz", EIGHT, 0, False),
         ("DAQ 8, sends in hook", EIGHT, 0, True),
         ("SHORT_UPLOAD @100 Hz", (), 10, False))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=4000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("-i", "--interface", default="virtual",
                    choices=("virtual", "udp_multicast"),
                    help="udp_multicast: inside an isolated namespace only")
    args = ap.parse_args()
    rows = []
    for label, names, poll, in_hook in CASES:
        hook: list[int] = []
        sends, ctrl_a, ctrl_b, with_, without = [], [], [], [], []
        for _ in range(args.rounds):
            a = Pair(xcp=True, interface=args.interface, in_hook=in_hook)
            b = Pair(xcp=False, interface=args.interface)
            if names:
                a.daq(names)
            elif poll:
                a.send(bytes((0xFF, 0)))
            interleaved(a, b, 2 * CHUNK, poll)  # warm
            a.hook_ns.clear()
            a.flush_ns = a.ctrl_ns = b.ctrl_ns = 0
            start_a, start_b = a.ctrl.runner.cycles, b.ctrl.runner.cycles
            w, wo = interleaved(a, b, args.cycles, poll)
            with_.append(w)
            without.append(wo)
            sends.append(a.flush_ns / (a.ctrl.runner.cycles - start_a))
            ctrl_a.append(a.ctrl_ns / (a.ctrl.runner.cycles - start_a))
            ctrl_b.append(b.ctrl_ns / (b.ctrl.runner.cycles - start_b))
            hook += a.hook_ns
            a.close()
            b.close()
        hook.sort()
        rows.append((label, statistics.median(hook) / 1e3, hook[int(0.99 * len(hook))] / 1e3,
                     statistics.median(sends) / 1e3, statistics.median(ctrl_a) / 1e3,
                     statistics.median(ctrl_b) / 1e3, statistics.median(with_) / 1e3,
                     statistics.median(without) / 1e3))
    print(f"{args.interface}, {args.rounds} rounds x {args.cycles} cycles per case")
    print("hook: XcpLink.cycle (+ the sends, 'in hook'); sends: DTOs sent per cycle; ctrl: "
          "the controller's whole CPU per cycle (its polls: reads, cycle, echoes), with the "
          "slave vs without; pair: both nodes and the master, with vs without (us)")
    print(f"{'case':22s} {'hook p50':>8s} {'hook p99':>8s} {'sends':>7s} {'ctrl':>7s} "
          f"{'no xcp':>7s} {'ratio':>6s} {'pair':>7s} {'no xcp':>7s} {'ratio':>6s}")
    for label, p50, p99, send_us, ca, cb, w, wo in rows:
        print(f"{label:22s} {p50:8.2f} {p99:8.2f} {send_us:7.1f} {ca:7.1f} {cb:7.1f} "
              f"{ca / cb:6.3f} {w:7.1f} {wo:7.1f} {w / wo:6.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
