"""One draw of the spread campaign as a lockstep run over the bus, beside its campaign row.

Writes the draw's plant (``[plant]``, ``[plant.arm]``, ``[plant.current]``) and the law's
controller configuration (its tuned gains, the estimator it was tuned with) as TOML, runs
``uwarm-hil run --lockstep`` with them and prints the run's tracking figures next to the
campaign's.  The lockstep run reproduces the simulation's plant trajectory bit for bit, but
computes its metrics from the controller's own trace (encoder angles, the torque before the
bus's quantisation), so the figures agree to about the encoder's resolution, not to the bit.
Only draws whose reference is the paper's or a circle (the controller's own Trajectory).

    flock /tmp/uwarm-rt.lock nice -n 19 .venv/bin/python tools/spread_lockstep.py \\
        --draw 4 --law sm_pidfc_fixed
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any

from uwarm_hil.experiments.spread import campaign as C
from uwarm_hil.experiments.spread import draws as D
from uwarm_hil.experiments.spread.laws import ESTIMATORS, TUNED_WITH, law_params
from uwarm_hil.experiments.spread.references import CIRCLE


def _toml(sections: dict[str, dict[str, Any]]) -> str:
    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, str):
            return json.dumps(v)
        return repr(float(v)) if isinstance(v, float) else str(v)

    out = []
    for name, entries in sections.items():
        if name:
            out.append(f"[{name}]")
        out += [f"{k} = {value(v)}" for k, v in entries.items()]
        out.append("")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--draw", type=int, required=True)
    ap.add_argument("--law", required=True)
    ap.add_argument("--campaign", type=Path, default=Path("docs/data/spread"))
    ap.add_argument("--out", type=Path, default=Path("results/spread_lockstep"))
    args = ap.parse_args(argv)
    summary = json.loads((args.campaign / "summary.json").read_text())
    if args.law not in summary["tuned"]:
        print(f"spread_lockstep: {args.law} is not in the campaign", file=sys.stderr)
        return 2
    row = D.draw(args.draw + 1, summary["seed"], summary["duration_s"])[args.draw]
    if row["shape"] != CIRCLE:
        print(f"spread_lockstep: draw {args.draw}'s reference is {row['reference']}: only the "
              "paper's and circles run in the controller as configured", file=sys.stderr)
        return 2
    plant = D.plant_of(row)
    law = law_params(C.law_of(args.law), summary["tuned"][args.law])
    nominal = D.nominal()
    args.out.mkdir(parents=True, exist_ok=True)
    arm = {f.name: getattr(plant.arm, f.name) for f in fields(plant.arm)}
    cur = {f.name: getattr(plant.current, f.name) for f in fields(plant.current)}
    (args.out / "plant.toml").write_text(_toml({"plant": {"model": plant.model},
                                                "plant.arm": arm, "plant.current": cur}))
    lp = {f.name: getattr(law, f.name) for f in fields(law) if f.name != "fuzzy"}
    ctrl = {"": dict(ESTIMATORS[TUNED_WITH]), "law": lp,
            "law.fuzzy": {"s_scale": law.fuzzy.s_scale, "sdot_scale": law.fuzzy.sdot_scale},
            "nominal": {f.name: getattr(nominal, f.name) for f in fields(nominal)},
            "trajectory": {"amplitude1": row["ref0"], "amplitude2": row["ref1"],
                           "period": row["ref2"]}}
    (args.out / "controller.toml").write_text(_toml(ctrl))
    cmd = [str(Path(sys.executable).parent / "uwarm-hil"), "run", "--lockstep", "--duration",
           f"{summary['duration_s']:g}", "--plant-config", str(args.out / "plant.toml"),
           "--controller-config", str(args.out / "controller.toml"), "--out",
           str(args.out / "run"),
           # `uwarm-hil run` passes its own --law / --model (defaults: sm_pidfc_exp, cylinder)
           # to the nodes, over the config files' values: name them
           "--law", law.law, "--model", plant.model]
    print(" ".join(cmd), file=sys.stderr)
    rc = subprocess.run(cmd, check=False).returncode
    stored = [r for r in C.read_rows(args.campaign / "rows.csv.gz")
              if r["draw"] == args.draw and r["law"] == args.law]
    fresh = C.run_rows([row], {args.law: summary["tuned"][args.law]}, summary["duration_s"])[0]
    print(f"campaign row: {stored[0] if stored else 'none (not run on this draw)'}")
    print(f"simulated now: error {fresh['error']:.4f} %, TV {fresh['tv']:.2f} "
          f"({fresh['tv_steady']:.2f} steady) N m/s")
    return rc


if __name__ == "__main__":
    sys.exit(main())
