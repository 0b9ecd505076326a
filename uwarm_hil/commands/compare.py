"""``uwarm-hil compare``: every law tuned by the same procedure, then evaluated off-design.

For each sensing path (ideal q, q' and the HIL's encoder counts + velocity estimator with
the torque quantised as on the bus): a small grid per law on the design case, the best
candidate within the torque-TV budget kept, and run unchanged on other cases (another
reference, the other plant, +-30 % model error, a 0.2 m/s current).  The procedure is in
``uwarm_hil.experiments.comparison``.  Deterministic, simulated time.
"""

from __future__ import annotations

import argparse
import sys

from uwarm_common.cli_support import SIM_DURATION, number
from uwarm_common.runlog import write_json
from uwarm_hil.experiments.comparison import COMPARED_LAWS, TV_BUDGET, compare, render_markdown
from uwarm_hil.reporting.outdir import writable_folder


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--measurement", nargs="+", choices=("ideal", "encoder"),
                   default=["ideal", "encoder"])
    p.add_argument("--duration", type=SIM_DURATION, default=10.0,
                   help="simulated seconds per run (10)")
    p.add_argument("--budget", type=number(0.0, 1e9, low_open=True, unit="N m/s"),
                   default=TV_BUDGET, help="torque TV bound [N m/s]")
    p.add_argument("--laws", nargs="+", choices=COMPARED_LAWS, default=list(COMPARED_LAWS))
    p.add_argument("--workers", type=int, default=2,
                   help="simulation processes (2; 1 on a machine shared with real-time runs)")
    p.add_argument("--out", default="results/compare")


def main(args: argparse.Namespace) -> int:
    out = writable_folder(args.out)
    md = ["# Fair comparison", ""]
    results = {}
    for measurement in args.measurement:
        print(f"tuning and evaluating on the {measurement} sensing path ...", file=sys.stderr)
        r = compare(measurement, args.duration, args.budget, tuple(args.laws),
                    max(1, args.workers))
        results[measurement] = r
        md.append(render_markdown(r))
    write_json(out / "compare.json", results)
    (out / "compare.md").write_text("\n".join(md))
    print("\n".join(md))
    print(f"wrote {out}/compare.json and compare.md", file=sys.stderr)
    return 0
