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
from pathlib import Path

from scripted import T0, P, Scripted, min_of_medians

from uwarm_common.codec import load_codec
from uwarm_common.protocol import State

WARMUP = 300  # cycles before the timed ones (ENABLE, the observer's start)


def run(cycles: int, trace: list[str] | None = None, node_off: bool = False
        ) -> dict[str, list[int]]:
    """Per-piece thread CPU times [ns] of the cycles after the warm-up.  ``node_off``: the
    plant and the frames only (the count to subtract from a run's to get the node's)."""
    sc = Scripted(load_codec())
    node, bus, clock, c = sc.node, sc.bus, sc.clock, sc.times
    out: dict[str, list[int]] = {k: [] for k in ("read", "update", "write", "record", "exec")}
    tick = time.thread_time_ns
    for k in range(WARMUP + cycles):
        now = T0 + k * P + node.phase_ns
        sc.plant_period(k, now)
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
        tau = sc.torque_sent()
        if trace is not None:
            trace.append(f"{k} {int(node.sup.state)} {tau[0]!r} {tau[1]!r}")
        if k >= WARMUP:
            out["read"].append(t1 - t0)
            out["update"].append(t2 - t1)
            out["write"].append(t3 - t2)
            out["record"].append(t4 - t3)
            out["exec"].append(t3 - t0)
    if not node_off:
        sc.check(State.ACTIVE, "stay ACTIVE")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cycles", type=int, default=2000)
    p.add_argument("--repeat", type=int, default=1, help="passes; the minimum of medians")
    p.add_argument("--trace", type=Path, help="write each cycle's state and torques here")
    p.add_argument("--node-off", action="store_true",
                   help="the scripted plant and frames only (subtract from a run's count)")
    a = p.parse_args(argv)
    trace: list[str] | None = [] if a.trace else None
    best = min_of_medians(run(a.cycles, trace if i == 0 else None, a.node_off)
                          for i in range(a.repeat))
    if a.trace and trace is not None:
        a.trace.write_text("\n".join(trace) + "\n")
    print(" ".join(f"{k} {v:.2f}" for k, v in best.items()) + " (us, thread CPU, "
          f"min of {a.repeat} medians of {a.cycles} cycles)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
