"""``uwarm-hil compare``: every law tuned by the same procedure, then evaluated off-design.

For each sensing path (ideal q, q' and the HIL's encoder counts + velocity estimator with
the torque quantised as on the bus): a small grid per law on the design case, the best
candidate within the torque-TV budget kept, and run unchanged on other cases (another
reference, the other plant, +-30 % model error, a 0.2 m/s current).  The procedure is in
``uwarm_hil.comparison``.  Deterministic, simulated time.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uwarm_common.timing import write_json_atomic
from uwarm_hil.comparison import COMPARED_LAWS, TV_BUDGET, compare, render_markdown


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="tune every law the same way, compare off-design",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--measurement", nargs="+", choices=("ideal", "encoder"),
                   default=["ideal", "encoder"])
    p.add_argument("--duration", type=float, default=10.0, help="seconds per run")
    p.add_argument("--budget", type=float, default=TV_BUDGET, help="torque TV bound [N m/s]")
    p.add_argument("--laws", nargs="+", choices=COMPARED_LAWS, default=list(COMPARED_LAWS))
    p.add_argument("--out", default="results/compare")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if args.duration <= 0 or args.budget <= 0:
        print("compare: --duration and --budget must be > 0", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    md = ["# Fair comparison", ""]
    results = {}
    for measurement in args.measurement:
        print(f"tuning and evaluating on the {measurement} sensing path ...", file=sys.stderr)
        r = compare(measurement, args.duration, args.budget, tuple(args.laws))
        results[measurement] = r
        md.append(render_markdown(r))
    write_json_atomic(out / "compare.json", results)
    (out / "compare.md").write_text("\n".join(md))
    print("\n".join(md))
    print(f"wrote {out}/compare.json and compare.md", file=sys.stderr)
    return 0
