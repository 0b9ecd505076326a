"""``uwarm-hil paper``: the paper's comparison of the three laws, in simulated time.

Prints and saves the "percentage of tracking error" table (our definition next to it),
RMS/max errors, torque RMS/peak, chattering and the Lyapunov monitor, for both plants, and
figures in the spirit of the paper's Fig. 6-9.  Deterministic: same output every run.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from controller.laws import LawName
from uwarm_common.arm_model import MODELS, Model
from uwarm_common.cli_support import SIM_DURATION, number
from uwarm_common.config import to_dict
from uwarm_common.runlog import write_json
from uwarm_hil.experiments import experiment
from uwarm_hil.experiments.evaluation import run_paper_case
from uwarm_hil.experiments.pool import interruptible_pool, map_with_progress
from uwarm_hil.reporting.outdir import writable_folder
from uwarm_hil.simulation.closed_loop import Measurement
from uwarm_hil.simulation.metrics import STEADY_AFTER_S

GAIN_SCALE = number(0.0, 1e3, low_open=True)
DEFINITION = ("percent_tracking_error = 100 * RMS(e) / RMS(q_d - mean(q_d)), both joints "
              "pooled over the whole run (RMS tracking error relative to RMS reference motion)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=SIM_DURATION, default=experiment.DURATION_S,
                   help=f"simulated seconds per run ({experiment.DURATION_S:g})")
    p.add_argument("--measurement", choices=("ideal", "encoder"), default="ideal",
                   help="ideal q, q' (the paper's assumption) or encoder counts + estimator")
    p.add_argument("--baseline-gain-scale", type=GAIN_SCALE, default=1.0, metavar="X",
                   help="multiply the conventional SMC's switching gain by X (the SM-PIDFC "
                        "laws keep theirs): X < 1 sizes the baseline below the model-error "
                        "bound, the condition under which the paper's 10 %% comes out")
    p.add_argument("--out", default="results/paper", help="output folder")
    p.add_argument("--no-plots", action="store_true")


def _job(args: tuple[Model, LawName, float, Measurement, str | None, float]
         ) -> dict[str, Any]:
    plant, law, duration, measurement, plot_dir, baseline_scale = args
    scale = baseline_scale if law == "smc" else 1.0
    m, result = run_paper_case(plant, law, duration, measurement, scale)
    if plot_dir:
        from uwarm_hil.reporting.plots import tracking_figures

        tr = result.trace
        kf = tr[:, 15:17] if law != "smc" else None
        tracking_figures(Path(plot_dir), f"{law} ({plant} plant)", tr[:, 0], tr[:, 1:3],
                         tr[:, 5:7], tr[:, 7:9], kf, tr[:, 11:13])
        np.savez_compressed(Path(plot_dir) / "trace.npz", trace=tr)
    return {"plant": plant, "law": law, "metrics": m}


def main(args: argparse.Namespace) -> int:
    out = writable_folder(args.out)
    jobs = [(plant, law, args.duration, args.measurement,
             None if args.no_plots else str(out / plant / law), args.baseline_gain_scale)
            for plant in MODELS for law in experiment.PAPER_LAWS]
    print(f"running {len(jobs)} simulations of {args.duration:g} s ...", file=sys.stderr)
    with interruptible_pool(2) as pool:
        results = map_with_progress(pool, _job, jobs)
    table: dict[str, dict[str, Any]] = {plant: {} for plant in MODELS}
    for r in results:
        table[r["plant"]][r["law"]] = r["metrics"]
    write_json(out / "table.json", table["paper"])
    write_json(out / "table_cylinder.json", table["cylinder"])
    write_json(out / "experiment.json", {
        "definition": DEFINITION, "duration_s": args.duration, "measurement": args.measurement,
        "nominal_error_paper_plant": experiment.NOMINAL_ERROR,
        "gain_margin": experiment.GAIN_MARGIN,
        "baseline_gain_scale": args.baseline_gain_scale,
        "uncertainty_bound_nm": list(experiment.design_bound()),
        "paper_reported_percent": experiment.PAPER_REPORTED,
        "controller_config_example": to_dict(experiment.controller_config("paper",
                                                                          "sm_pidfc_exp")),
        "cylinder": table["cylinder"],
    })
    md = render_markdown(table, args)
    (out / "table.md").write_text(md)
    print(md)
    if not args.no_plots:
        from uwarm_hil.reporting.figures import comparison_figure, fuzzy_surface_figure

        fuzzy_surface_figure(out / "fuzzy_surface.png")
        for plant in MODELS:
            comparison_figure(out / f"comparison_{plant}.png", out / plant, experiment.PAPER_LAWS,
                              plant)
    from uwarm_hil.reporting.report import render

    print(f"wrote {out}/table.json, table.md, figures; report {render(out)}", file=sys.stderr)
    return 0


def render_markdown(table: dict[str, dict[str, Any]], args: argparse.Namespace) -> str:
    lines = [f"# Paper experiment ({args.duration:g} s, {args.measurement} measurement)", "",
             f"Definition: {DEFINITION}.", ""]
    if args.baseline_gain_scale != 1.0:
        lines += [f"Conventional SMC gain x {args.baseline_gain_scale:g} of the procedure's "
                  f"(= {args.baseline_gain_scale * experiment.GAIN_MARGIN:.2f} x the model-error "
                  "bound on the paper plant); SM-PIDFC gains unchanged.", ""]
    for plant in MODELS:
        lines += [f"## {plant} plant", "",
                  "| law | % tracking error | paper's % | RMS e1, e2 [mrad] | max e1, e2 [mrad] "
                  f"| max e1, e2 after {STEADY_AFTER_S:g} s [mrad] "
                  "| torque RMS [N m] | torque peak [N m] | torque TV [N m/s] "
                  f"| TV after {STEADY_AFTER_S:g} s [N m/s] | HF power >50 Hz "
                  "| Eq. 27 violations |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for law in experiment.PAPER_LAWS:
            m = table[plant][law]
            lines.append(
                f"| {law} | {m['percent_tracking_error']:.3f} | "
                f"{experiment.PAPER_REPORTED[law]:g} | "
                f"{m['rms_error_rad'][0] * 1e3:.2f}, {m['rms_error_rad'][1] * 1e3:.2f} | "
                f"{m['max_error_rad'][0] * 1e3:.2f}, {m['max_error_rad'][1] * 1e3:.2f} | "
                f"{_mrad_pair(m['max_error_steady_rad'])} | "
                f"{m['torque_rms_nm'][0]:.2f}, {m['torque_rms_nm'][1]:.2f} | "
                f"{m['torque_peak_nm'][0]:.1f}, {m['torque_peak_nm'][1]:.1f} | "
                f"{m['chattering_tv_nm_per_s']:.1f} | "
                f"{_tv(m['chattering_tv_steady_nm_per_s'])} | "
                f"{m['torque_hf_power_fraction']:.3f} | "
                f"{100 * m['lyapunov_violation_rate']:.1f} % |")
        lines.append("")
    return "\n".join(lines)


def _mrad_pair(values: list[float] | None) -> str:
    return "-" if values is None else f"{values[0] * 1e3:.2f}, {values[1] * 1e3:.2f}"


def _tv(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def dump(obj: Any) -> str:
    return json.dumps(obj, indent=2)
