"""The spread campaign of issue 25: every law with its tuned gains over drawn plants,
currents and references (``uwarm_hil.experiments.spread.draws``), on the HIL sensing path.

    nice -n 19 .venv/bin/python tools/spread_campaign.py --n 10000 --out docs/data/spread \
        --figures docs

One process (the compiled loop, ``uwarm_hil.experiments.spread.kernel``); a progress line per chunk.
Writes rows.csv.gz (one row per draw and law), summary.json and spread.md (the tables).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from uwarm_hil.experiments.spread import campaign as C
from uwarm_hil.experiments.spread import draws as D
from uwarm_hil.experiments.spread.laws import LAWS
from uwarm_hil.experiments.spread.report import render

LABELS = (*LAWS, C.OPERATING_POINT_LABEL)
TUNED = Path("docs/data/fair/tuned.json")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=10_000, help="draws")
    ap.add_argument("--seed", type=int, default=2025)
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per run")
    ap.add_argument("--tuned", type=Path, default=TUNED,
                    help="the laws' tuned knobs (tools/fair_compare.py writes it)")
    ap.add_argument("--laws", nargs="+", choices=LABELS, default=list(LAWS))
    ap.add_argument("--others", nargs="*", choices=LABELS, default=[],
                    help="laws run on the first --others-n draws only (a paired subset)")
    ap.add_argument("--others-n", type=int, default=1000)
    ap.add_argument("--cycle", action="store_true",
                    help="draw k runs with law k mod the number of --laws only (each law on "
                         "1 / len(--laws) of the draws, all drawn alike)")
    ap.add_argument("--workers", type=int, default=1,
                    help="processes (at most one per core on a shared machine)")
    ap.add_argument("--chunk", type=int, default=250, help="runs per compiled call")
    ap.add_argument("--out", type=Path, default=Path("results/spread"))
    ap.add_argument("--figures", type=Path, default=None,
                    help="folder for the PNG figures (docs/ for RESULTS.md's)")
    args = ap.parse_args(argv)
    if args.n < 1 or not args.duration > 0 or args.chunk < 1:
        print("spread_campaign: --n and --chunk must be >= 1, --duration > 0", file=sys.stderr)
        return 2
    if not args.tuned.is_file():
        print(f"spread_campaign: {args.tuned} is not a file (run tools/fair_compare.py)",
              file=sys.stderr)
        return 2
    tuned = C.load_tuned(args.tuned)
    laws = {law: tuned[law] for law in args.laws}
    others = {law: tuned[law] for law in args.others if law not in laws}
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows = D.draw(args.n, args.seed, args.duration)
    results = C.run_rows(rows, laws, args.duration, args.chunk, cycle=args.cycle,
                         workers=args.workers)
    if others:
        results += C.run_rows(rows[:args.others_n], others, args.duration, args.chunk,
                              label="spread, the other laws", workers=args.workers)
    wall = time.perf_counter() - t0
    summary = {"n": args.n, "seed": args.seed, "duration_s": args.duration,
               "tuned": {**laws, **others},
               "cycle": args.cycle,
               "runs": {label: sum(r["law"] == label for r in results)
                        for label in {**laws, **others}},
               "wall_s": wall, "laws": C.summarise(results), "paired": C.paired(results)}
    C.write_rows(args.out / "rows.csv.gz", results)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
    (args.out / "spread.md").write_text(render(summary))
    if args.figures is not None:
        from uwarm_hil.experiments.spread.plots import spread_figures

        args.figures.mkdir(parents=True, exist_ok=True)
        for p in spread_figures(results, args.figures):
            print(f"wrote {p}", file=sys.stderr)
    print(render(summary))
    print(f"{len(results)} runs in {wall:.0f} s wall; wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
