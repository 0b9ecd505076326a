"""Which project files one controller cycle runs through (docs/architecture.md's two walks).

The real controller node and DBC-profile I/O, on a scripted bus: the plant's frames (one
ENCODER_FEEDBACK per period, its PLANT_CHALLENGE every 10) with chosen arrival times, the
paper plant advanced with the torque the node sent.  One cycle is traced with
``sys.setprofile`` from ``ControllerNode.read`` to the end of ``ControllerNode.write``:

- ``torque``: ACTIVE, one fresh feedback frame, no status frame due (encoder -> torque);
- ``enable``: FAULT (the plant fell silent), then ENABLE arrives with a feedback frame.

A cycle where one of the bound streams enters a new epoch (every 16 frames; the node's own
torque stream starts at a random one) also runs ``uwarm_common/e2e.py`` (the new CRC seed).

  python tools/trace_cycle.py [--functions]
"""

from __future__ import annotations

import argparse
import sys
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


def run(functions: bool) -> dict[str, Tracer]:
    sc = Scripted(load_codec())
    node, bus, clock, c = sc.node, sc.bus, sc.clock, sc.times
    operator = Transmitter(sc.codec["OPERATOR_COMMAND"])
    traced: dict[str, Tracer] = {}
    silent = range(150, 160)  # the plant falls silent: FEEDBACK_STALE, then FAULT
    for k in range(200):
        now = T0 + k * P + node.phase_ns
        sc.plant_period(k, now, feedback=k not in silent)
        which = None
        if k == 101 and node.sup.state == State.ACTIVE:
            which = "torque"
        if k == 170 and node.sup.state == State.FAULT:
            operator.values[operator.codec.index("OpCmd_Command")] = int(OpCommand.ENABLE)
            bus.put(operator.codec.frame_id, operator.pack(), now - 100_000)
            which = "enable"
        clock[0] = c.deadline = c.wake = now
        if which:
            traced[which] = Tracer(functions)
            sys.setprofile(traced[which])
        node.read(now)
        clock[0] = c.read_done = now + 20_000
        node.update(clock[0])
        clock[0] = c.update_done = now + 40_000
        node.write(clock[0])
        sys.setprofile(None)
        clock[0] = c.write_done = now + 60_000
        node.record(c)
        node.after(clock[0])
        node.runner.cycles += 1
        sc.torque_sent()
    sc.check(State.ACTIVE, "run as planned")
    if set(traced) != {"torque", "enable"}:
        raise SystemExit(f"the script did not run as planned: traced {sorted(traced)}")
    return traced


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--functions", action="store_true", help="list functions, not files")
    args = p.parse_args(argv)
    for name, t in run(args.functions).items():
        files = {s.split(":")[0] for s in t.seen}
        print(f"{name}: {len(files)} files, {len(t.pairs)} pairs of files calling each other")
        law = files - t.outside_core
        print(f"  ({len(files) - len(law)} outside the law: the core and what runs around it; "
              f"{len(law)} only below ControllerCore.step: {', '.join(sorted(law))})")
        for s in t.seen:
            print(f"  {s}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
