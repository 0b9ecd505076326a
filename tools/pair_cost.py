"""What each node does per 1 ms period, per profile, on a fake clock (no socket, no real time).

The real controller node and the real plant node (the DBC profile, or ``--fd``: the secured
CAN FD profile with a key) on two scripted buses wired to each other: a frame one node
sends arrives at the other at once.  Each period the plant runs its five substeps (read,
update, write, record, after, as its runner would) and the controller its cycle; the thread
CPU time of each is taken per period.  Prints the medians per period after a warm-up:
the plant's whole period (its five substeps), its feedback substep, and the controller's
exec; the minimum over ``--repeat`` passes.  The same script for both profiles, so the
ratio says what the secured profile costs each node (issue 21: ``--fd`` lagged more).

  python tools/pair_cost.py [--fd] [--periods N] [--repeat R]
"""

from __future__ import annotations

import argparse
import secrets
import sys
import time
from dataclasses import replace
from pathlib import Path

import can
from scripted import min_of_medians

from controller.config import load_controller_config
from controller.node import ControllerNode
from plant_emulator.node import PlantNode
from plant_emulator.node_config import PlantNodeConfig
from uwarm_common.codec import load_codec
from uwarm_common.port import BusPort
from uwarm_common.protocol import State
from uwarm_common.runner import CycleTimes
from uwarm_common.secured import FD_DBC_PATH
from uwarm_common.timing import RealtimeConfig

ROOT = Path(__file__).resolve().parents[1]
P = 1_000_000  # 1 kHz
WARMUP = 500


class WiredBus:
    """One node's side: what the other side sent, handed out in order."""

    def __init__(self) -> None:
        self.queue: list[can.Message] = []
        self.peer: WiredBus | None = None
        self.now = 0

    def recv(self, timeout: float = 0.0) -> can.Message | None:
        return self.queue.pop(0) if self.queue else None

    def send(self, msg: can.Message) -> None:
        assert self.peer is not None
        m = can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                        is_extended_id=False, is_fd=msg.is_fd, bitrate_switch=msg.is_fd)
        m.timestamp = float(self.now)  # read back exactly by the patched arrival_ns
        self.peer.queue.append(m)


def run(periods: int, fd: bool) -> dict[str, list[int]]:
    key = secrets.token_bytes(16) if fd else None
    codec = load_codec(FD_DBC_PATH if fd else None)
    clock = [10_000 * P]
    BusPort.arrival_ns = lambda self, msg: int(msg.timestamp)  # type: ignore[method-assign]
    cbus, pbus = WiredBus(), WiredBus()
    cbus.peer, pbus.peer = pbus, cbus
    ccfg = replace(load_controller_config(ROOT / "configs" / "operating-point.toml"),
                   enable_on_start=True, realtime=RealtimeConfig(enabled=False))
    pcfg = PlantNodeConfig(realtime=RealtimeConfig(enabled=False))
    ctl = ControllerNode(ccfg, cbus, codec, clock=lambda: clock[0],  # type: ignore[arg-type]
                         frame_key=key)
    plant = PlantNode(pcfg, pbus, codec, clock=lambda: clock[0],  # type: ignore[arg-type]
                      frame_key=key)
    sub = plant.substeps
    sub_ns = P // sub
    pc, cc = plant.runner.times, CycleTimes()
    tick = time.thread_time_ns
    out: dict[str, list[int]] = {"plant_period": [], "plant_tick": [], "controller_exec": [],
                                 "controller_cycle": []}
    plant.io.send_status()  # the epoch first (its challenge frame), as the real-time I/O does
    for k in range(WARMUP + periods):
        base = 10_000 * P + k * P
        period_ns = tick_ns = 0
        for s in range(sub):  # the plant's five substeps; feedback goes out on the first
            now = base + s * sub_ns
            clock[0] = cbus.now = pbus.now = now
            pc.index, pc.deadline, pc.wake = k * sub + s, now, now
            t0 = tick()
            plant.read(now)
            plant.update(now)
            plant.write(now)
            pc.read_done = pc.update_done = pc.write_done = now
            plant.record(pc)
            plant.after(now)
            dt = tick() - t0
            period_ns += dt
            if s == 0:
                tick_ns = dt
        now = base + 300_000  # the controller wakes 0.3 ms after the feedback went out
        clock[0] = cbus.now = pbus.now = now
        cc.deadline = cc.wake = now
        t0 = tick()
        ctl.read(now)
        ctl.update(now)
        ctl.write(now)
        t1 = tick()
        cc.read_done = cc.update_done = cc.write_done = now
        ctl.record(cc)
        ctl.after(now)
        t2 = tick()
        ctl.runner.cycles += 1
        if k >= WARMUP:
            out["plant_period"].append(period_ns)
            out["plant_tick"].append(tick_ns)
            out["controller_exec"].append(t1 - t0)
            out["controller_cycle"].append(t2 - t0)
    if ctl.sup.state != State.ACTIVE:
        raise SystemExit(f"the pair did not stay ACTIVE: {ctl.sup.state.name}, "
                         f"fault {ctl.sup.fault.name}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fd", action="store_true", help="the secured CAN FD profile")
    p.add_argument("--periods", type=int, default=2000)
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args(argv)
    best = min_of_medians(run(a.periods, a.fd) for _ in range(a.repeat))
    print(("fd " if a.fd else "dbc ") + " ".join(f"{k} {v:.1f}" for k, v in best.items())
          + f" (us per period, thread CPU, min of {a.repeat} medians of {a.periods})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
