"""Python opcodes and calls per controller cycle: cycle_cost.py's scripted cycle under
``sys.settrace`` (``f_trace_opcodes``), counted per file.  Exact up to the random epochs
(a stream entering a new epoch recomputes its CRC seed), blind to C (math, builtins).

  python tools/opcode_cost.py [--tree DIR] [--cycles N1 N2] [--top K]

(count over a run of N2 cycles - over N1) / (N2 - N1): the set-up and warm-up cancel.  Runs
the checkout's own tools/cycle_cost.py (``--tree``: another checkout, with its venv's python).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from types import FrameType
from typing import Any


def count(run: Any, cycles: int) -> tuple[Counter[str], int]:
    """Opcodes per file and Python calls of ``run(cycles)``."""
    ops: Counter[str] = Counter()
    calls = [0]

    def local(frame: FrameType, event: str, arg: Any) -> Any:
        if event == "opcode":
            ops[frame.f_code.co_filename] += 1
        return local

    def on_call(frame: FrameType, event: str, arg: Any) -> Any:
        calls[0] += 1
        frame.f_trace_opcodes = True
        return local

    sys.settrace(on_call)
    try:
        run(cycles)
    finally:
        sys.settrace(None)
    return ops, calls[0]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tree", type=Path, default=Path(__file__).resolve().parents[1])
    p.add_argument("--cycles", type=int, nargs=2, default=[200, 1200], metavar=("N1", "N2"))
    p.add_argument("--top", type=int, default=8, help="files listed")
    a = p.parse_args(argv)
    tree = a.tree.resolve()
    sys.path.insert(0, str(tree / "tools"))
    import cycle_cost

    (o1, c1), (o2, c2) = (count(cycle_cost.run, n) for n in a.cycles)
    n = a.cycles[1] - a.cycles[0]
    per_file = {f: (o2[f] - o1[f]) / n for f in o2.keys() | o1.keys()}

    def where(f: str) -> str:
        return Path(f).relative_to(tree).as_posix() if f.startswith(f"{tree}/") else f

    groups: Counter[str] = Counter()
    for f, v in per_file.items():
        top = where(f).split("/")[0] + "/" if where(f) != f else "(stdlib, generated codecs)"
        groups["(site-packages)" if top == ".venv/" else top] += v
    print(f"{sum(per_file.values()):,.1f} opcodes, {(c2 - c1) / n:,.1f} Python calls per cycle "
          f"(cycles {a.cycles[1]} - {a.cycles[0]})")
    for g, v in groups.most_common():
        print(f"  {v:10,.1f}  {g}")
    for f, v in sorted(per_file.items(), key=lambda kv: -kv[1])[:a.top]:
        print(f"  {v:10,.1f}  {where(f)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
