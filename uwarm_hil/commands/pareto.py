"""``uwarm-hil pareto``: tracking error against chattering, one front per law.

Each law's gains are scaled together (x1/8 .. x8 of the default, which is x1) and run on
the design case.  A law is better at a chattering level if its front lies below the others
there; the stars are the default gains.  The sensing path (ideal q, q' or the HIL's
encoder counts + velocity estimator), the nominal model's error and a current are options:
a front measured with ideal sensing says nothing about the encoder path.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from controller.laws import LAWS, LawName
from uwarm_common.arm_model import MODELS
from uwarm_common.cli_support import (
    CURRENT_M_S,
    SIM_DURATION,
    add_nominal_error,
    number,
)
from uwarm_common.runlog import write_json
from uwarm_hil.experiments.evaluation import Case, run_case
from uwarm_hil.experiments.experiment import default_law_params
from uwarm_hil.experiments.gains import scaled_gains
from uwarm_hil.experiments.pool import interruptible_pool, map_with_progress
from uwarm_hil.reporting.outdir import writable_folder
from uwarm_hil.simulation.closed_loop import Measurement

SCALES = (0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
SCALE = number(0.0, 1e3, low_open=True)  # x0 would be no controller at all


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", choices=MODELS, default="paper", dest="plant",
                   help="plant arm model (the name `uwarm-hil run` and uwarm-plant use)")
    p.add_argument("--plant", choices=MODELS, dest="plant", help=argparse.SUPPRESS)  # old name
    p.add_argument("--duration", type=SIM_DURATION, default=10.0,
                   help="simulated seconds per run (10)")
    p.add_argument("--scales", type=SCALE, nargs="+", default=list(SCALES),
                   help="gain multipliers, each > 0 (default: x1/8 .. x8)")
    p.add_argument("--laws", nargs="+", choices=LAWS, default=list(LAWS))
    p.add_argument("--measurement", choices=("ideal", "encoder"), default="ideal",
                   help="ideal q, q' or the HIL path: encoder counts + velocity estimator")
    add_nominal_error(p, "default: the experiment's stated error on the paper plant, "
                         "Table 1 on the cylinder plant")
    p.add_argument("--current", type=CURRENT_M_S, default=0.0, metavar="M_PER_S")
    p.add_argument("--out", default="results/pareto")


def _job(a: tuple[Case, LawName, float, float, Measurement]) -> dict[str, Any]:
    case, law, duration, scale, measurement = a
    m = run_case(scaled_gains(default_law_params(law), law, scale), case, measurement,
                 duration)
    return {"law": law, "scale": scale, "error": m["percent_tracking_error"],
            "chattering": m["chattering_tv_nm_per_s"], "metrics": m}


def best_law_by_level(points: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """For each point's chattering level: the law with the lowest error at or below it."""
    levels = sorted({p["chattering"] for p in points})
    out = []
    for level in levels:
        best: dict[str, float] = {}
        for p in points:
            if p["chattering"] <= level:
                best[p["law"]] = min(best.get(p["law"], float("inf")), p["error"])
        winner = min(best, key=lambda k: best[k])
        out.append({"chattering_budget": level, "best_law": winner, "error": best[winner]})
    return out


def main(args: argparse.Namespace) -> int:
    out = writable_folder(args.out)
    case = Case("pareto", args.plant, args.nominal_error, args.current)
    jobs = [(case, law, args.duration, s, args.measurement) for law in args.laws
            for s in args.scales]
    print(f"running {len(jobs)} simulations of {args.duration:g} s ...", file=sys.stderr)
    with interruptible_pool(2) as pool:
        points = map_with_progress(pool, _job, jobs)
    verdict = best_law_by_level(points)
    write_json(out / "pareto.json", {"plant": args.plant, "duration_s": args.duration,
                                            "case": case.describe(),
                                            "measurement": args.measurement,
                                            "points": points, "best_by_budget": verdict})

    from uwarm_hil.reporting.figures import pareto_figure  # plots extra, only when drawing

    pareto_figure(out / "pareto.png", points,
                  f"{case.describe()}, {args.measurement} sensing, {args.duration:g} s")
    print(f"{'law':15s} {'scale':>6s} {'error %':>9s} {'TV N m/s':>10s}")
    for p in points:
        print(f"{p['law']:15s} {p['scale']:6g} {p['error']:9.3f} {p['chattering']:10.1f}")
    print("\nbest law under a chattering budget (lowest error with TV <= budget):")
    for v in verdict:
        print(f"  TV <= {v['chattering_budget']:10.2f} N m/s: {v['best_law']:14s} "
              f"{v['error']:.3f} %")
    print(f"wrote {out}/pareto.json and pareto.png", file=sys.stderr)
    return 0
