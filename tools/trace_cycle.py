"""Which project files one controller cycle runs through (docs/architecture.md's two walks).

The real controller node and DBC-profile I/O, on a scripted bus: the plant's frames (one
ENCODER_FEEDBACK per period, its PLANT_CHALLENGE every 10) with chosen arrival times, the
paper plant advanced with the torque the node sent.  Cycles are traced with
``sys.setprofile``:

- ``torque``: 32 ACTIVE cycles with one fresh feedback frame each, from ``ControllerNode.read``
  to the end of ``ControllerNode.write`` (encoder -> torque frame).  The files of the most
  common cycle are listed; those only some cycles add, with how many: a status frame due
  (every 10th), a stream entering a new epoch (every 16 frames: the new CRC seed), the
  plant's challenge frame (every 10th);
- ``enable``: FAULT (the plant fell silent), then ENABLE arrives alone in its cycle (that
  period's feedback frame comes late): from ``read`` to the end of ``update``, the frame to
  the decision applied (supervisor ACTIVE, core started);
- ``enable_announced``: the rest of that cycle, ``write`` and ``after``: its torque frame
  and the status and verdict frames that say ACTIVE (real time sends them in ``after``);
- ``enable_with_feedback``: ESTOP, RESET, then ENABLE with a feedback frame in the same
  cycle, ``read`` to ``write``: the decision and the law's first step in one cycle.

  python tools/trace_cycle.py [--functions]
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from types import FrameType
from typing import Any

from scripted import T0, P, Scripted

from uwarm_common.codec import Transmitter, load_codec
from uwarm_common.protocol import OpCommand, State

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = tuple(str(ROOT / p) + "/" for p in ("controller", "uwarm_common", "plant_emulator"))


class Tracer:
    def __init__(self, functions: bool) -> None:
        self.functions = functions
        self.seen: list[str] = []
        self.pairs: set[tuple[str, str]] = set()
        self.outside_core: set[str] = set()  # files entered other than below the core's step

    def __call__(self, frame: FrameType, event: str, _arg: Any) -> None:
        if event != "call":
            return
        here = _ours(frame.f_code.co_filename)
        if here is None:
            return
        key = f"{here}:{frame.f_code.co_qualname}" if self.functions else here
        if key not in self.seen:
            self.seen.append(key)
        if not _below_core(frame):
            self.outside_core.add(here)
        caller = _ours(frame.f_back.f_code.co_filename) if frame.f_back else None
        if caller is not None and caller != here:
            self.pairs.add((caller, here))


def _below_core(frame: FrameType) -> bool:
    """Called (directly or not) by ``ControllerCore.step``: the law's side of the walk."""
    f = frame.f_back
    while f is not None:
        if f.f_code.co_qualname == "ControllerCore.step":
            return True
        f = f.f_back
    return False


def _ours(path: str) -> str | None:
    return str(Path(path).relative_to(ROOT)) if path.startswith(PACKAGES) else None


TORQUE_CYCLES = range(101, 133)  # 32 ACTIVE cycles: every alive counter value, two epochs


def run(functions: bool) -> dict[str, list[Tracer]]:
    sc = Scripted(load_codec())
    node, bus, clock, c = sc.node, sc.bus, sc.clock, sc.times
    operator = Transmitter(sc.codec["OPERATOR_COMMAND"])
    traced: dict[str, list[Tracer]] = {"torque": [], "enable": [], "enable_announced": [],
                                       "enable_with_feedback": []}
    silent = range(150, 160)  # the plant falls silent: FEEDBACK_STALE, then FAULT
    enables = {171: "enable", 191: "enable_with_feedback"}  # not a challenge frame's period
    for k in range(220):
        now = T0 + k * P + node.phase_ns
        which = None
        if k in TORQUE_CYCLES and node.sup.state == State.ACTIVE:
            which = "torque"
        if k in enables and node.sup.state in (State.FAULT, State.READY):
            operator.values[operator.codec.index("OpCmd_Command")] = int(OpCommand.ENABLE)
            bus.put(operator.codec.frame_id, operator.pack(), now - 100_000)
            which = enables[k]
        # the ENABLE frame alone in its cycle: the plant's frame of that period is late (it
        # comes with the next); its previous one keeps the feedback healthy
        sc.plant_period(k, now, feedback=k not in silent and which != "enable")
        if k == 180 and node.sup.state == State.ACTIVE:
            operator.values[operator.codec.index("OpCmd_Command")] = int(OpCommand.ESTOP)
            bus.put(operator.codec.frame_id, operator.pack(), now - 100_000)
        if k == 181:
            operator.values[operator.codec.index("OpCmd_Command")] = int(OpCommand.RESET)
            bus.put(operator.codec.frame_id, operator.pack(), now - 100_000)
        clock[0] = c.deadline = c.wake = now
        tracer = announce = None
        if which:
            tracer = Tracer(functions)
            traced[which].append(tracer)
            sys.setprofile(tracer)
        node.read(now)
        clock[0] = c.read_done = now + 20_000
        node.update(clock[0])
        clock[0] = c.update_done = now + 40_000
        if which == "enable":  # decided: the rest is its announcement (the status frames)
            announce = Tracer(functions)
            traced["enable_announced"].append(announce)
            sys.setprofile(announce)
        node.write(clock[0])
        sys.setprofile(None)  # the torque frame is out
        clock[0] = c.write_done = now + 60_000
        node.record(c)
        if announce is not None:
            sys.setprofile(announce)  # the state's status frames leave in ``after`` (real time)
        node.after(clock[0])
        sys.setprofile(None)
        node.runner.cycles += 1
        sc.torque_sent()
    sc.check(State.ACTIVE, "run as planned")
    if [len(traced[w]) for w in traced] != [len(TORQUE_CYCLES), 1, 1, 1]:
        raise SystemExit(f"the script did not run as planned: traced "
                         f"{ {w: len(t) for w, t in traced.items()} }")
    return traced


def _files(t: Tracer) -> list[str]:
    return list(dict.fromkeys(s.split(":")[0] for s in t.seen))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--functions", action="store_true", help="list functions, not files")
    args = p.parse_args(argv)
    for name, tracers in run(args.functions).items():
        counts = Counter(frozenset(_files(t)) for t in tracers)
        common, n = counts.most_common(1)[0]
        t = next(t for t in tracers if frozenset(_files(t)) == common)
        files = _files(t)
        print(f"{name}: {len(files)} files, {len(t.pairs)} pairs of files calling each other"
              + (f" (in {n} of {len(tracers)} cycles)" if len(tracers) > 1 else ""))
        law = set(files) - t.outside_core
        print(f"  ({len(files) - len(law)} outside the law: the core and what runs around it; "
              f"{len(law)} only below ControllerCore.step: {', '.join(sorted(law))})")
        for s in t.seen:
            print(f"  {s}")
        extra = Counter(f for t in tracers for f in set(_files(t)) - common)
        for f, k in sorted(extra.items()):
            print(f"  + {f} in {k} of {len(tracers)} cycles "
                  "(a status frame due, a new epoch, a challenge frame)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
