"""The fair comparison: every law, the same estimator, the same optimiser and budget.

Each law is tuned with scipy's COBYLA on the same design set, from several starts (``--starts``:
the procedure's defaults, x 1 and lambda 10, then points of a seeded Sobol sequence over the
knobs' box), each start with the same number of closed-loop evaluations (``--budget``), so every
law gets starts x budget.  The objective is the mean log10 of the tracking error % over the
design cases, under the constraint that the whole-run torque TV of every design case is <= 10 N
m/s.  Every gain the law has is free, within log-scaled bounds
(``uwarm_hil.experiments.spread.laws``).  Per start the best feasible evaluation is kept; the
law's tuned point is the best over its starts (if none was feasible, the lowest-TV one,
flagged), and the spread over the starts is reported.  The tuned point is then run unchanged on
held-out cases that had no say in the tuning, and, as an ablation at the same gains, with the
two other estimator options.

Every law runs on the HIL sensing path (2^20-count encoders, the torque quantised as on the bus;
bit for bit a lockstep run) with the operating point's estimator: the model-aided observer at 8
Hz (started at 30 Hz, tau 0.2 s) with bias cancellation.  The runs go through the compiled loop
(``uwarm_hil.experiments.spread.kernel``: the scalar simulation's torques to the bit).

    nice -n 19 .venv/bin/python tools/fair_compare.py --out docs/data/fair   # one process

Writes fair.json (every evaluation), fair.md (the tables) and tuned.json (each law's knobs,
which tools/spread_campaign.py reads), refreshed after each law.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from uwarm_hil.experiments.spread.fair import (
    DURATION_S,
    evaluate_tuned,
    render,
    tune,
    with_operating_point,
)
from uwarm_hil.experiments.spread.laws import LAWS, law_params


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--starts", type=int, default=5, help="COBYLA starts per law")
    ap.add_argument("--budget", type=int, default=60, help="evaluations per start")
    ap.add_argument("--laws", nargs="+", choices=LAWS, default=list(LAWS))
    ap.add_argument("--duration", type=float, default=DURATION_S, help="seconds per run")
    ap.add_argument("--out", default="results/fair")
    args = ap.parse_args(argv)
    if args.budget < 2 or args.starts < 1 or not args.duration > 0:
        print("fair_compare: --budget must be >= 2 (COBYLA needs a start and a step), "
              "--starts >= 1 and --duration > 0", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    for law in args.laws:
        t0 = time.perf_counter()
        tuned = tune(law, args.starts, args.budget, args.duration)
        knobs = tuned["best"]["knobs"]
        results[law] = {"knobs": knobs, "within_budget": tuned["within_budget"],
                        "at_bound": tuned["at_bound"], "evaluations": tuned["evaluations"],
                        "starts": tuned["starts"],
                        "evaluated": evaluate_tuned(law, knobs, args.duration),
                        "params": asdict(law_params(law, knobs)),
                        "wall_s": time.perf_counter() - t0, "trace": tuned["trace"]}
        (out / "fair.json").write_text(json.dumps(
            {"starts": args.starts, "budget": args.budget, "duration_s": args.duration,
             "laws": results}, indent=1, default=str))
        (out / "tuned.json").write_text(json.dumps(
            {k: {"knobs": r["knobs"], "within_budget": r["within_budget"],
                 "params": r["params"]} for k, r in results.items()}, indent=1, default=str))
        (out / "fair.md").write_text(render(results, args.starts, args.budget, args.duration))
        print(f"{law}: {tuned['evaluations']} evaluations, {results[law]['wall_s']:.0f} s",
              file=sys.stderr, flush=True)
    table = render(with_operating_point(results, args.duration), args.starts, args.budget,
                   args.duration)
    (out / "fair.md").write_text(table)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
