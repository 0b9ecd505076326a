"""The fair comparison: every law, the same estimator, the same optimiser and budget.

Each law is tuned with scipy's COBYLA on the same design set and with the same number of
closed-loop evaluations (``--budget``, default 30).  The objective is the mean log10 of the
tracking error % over the design cases, under the constraint that the whole-run torque TV of
every design case is <= 10 N m/s.  Every gain the law has is free, within log-scaled bounds:
the switching gain scale (the procedure's per-joint N1 / K, both joints together), lambda,
and where the law has them N2/N1, the fuzzy input scalings s_scale and sdot_scale, alpha,
phi.  The search starts at the procedure's defaults (x 1, lambda 10).  The tuned point is the
best feasible evaluation seen; if none was feasible, the one with the lowest TV, flagged.  It
is then run unchanged on held-out cases that had no say in the tuning, and, as an ablation
at the same gains, with the two other estimator options.

Every law runs on the HIL sensing path (2^20-count encoders, the torque quantised as on the
bus; bit for bit a lockstep run) with the operating point's estimator: the model-aided
observer at 8 Hz (started at 30 Hz, tau 0.2 s) with bias cancellation.

    nice -n 19 .venv/bin/python tools/fair_compare.py --out results/fair   # one process

Writes fair.json (every evaluation) and fair.md (the tables), refreshed after each law.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import Bounds, minimize

from controller.config import ControllerConfig
from controller.fuzzy import FuzzyScaling
from controller.laws import LawParams
from controller.trajectory import Trajectory
from plant_emulator.current import CurrentConfig
from plant_emulator.plant import PlantConfig
from uwarm_hil.evaluation import Case, metrics_of
from uwarm_hil.experiment import default_law_params
from uwarm_hil.sim import simulate

# the order they are tuned in (fair.md is refreshed after each)
LAWS = ("sm_pidfc_exp", "sm_pidfc_fixed", "smc_boundary", "sm_pidfc_sign", "smc")
TV_BUDGET = 10.0  # [N m/s], whole run, every design case
DURATION_S = 10.0  # default seconds per run

# name -> (low, high, default); all searched on a log scale
KNOBS: dict[str, tuple[float, float, float]] = {
    "gain": (0.1, 10.0, 1.0),  # x the procedure's switching gain (N1 = K), both joints
    "lam": (3.0, 40.0, 10.0),
    "n2_over_n1": (0.25, 8.0, 2.0),  # [s/rad]; the procedure's 1 / s_scale
    "s_scale": (0.05, 2.0, 0.5),
    "sdot_scale": (0.5, 50.0, 5.0),
    "alpha": (0.002, 0.5, 0.02),
    "phi": (0.005, 1.0, 0.05),
}
LAW_KNOBS = {
    "smc": ("gain", "lam"),
    "smc_boundary": ("gain", "lam", "phi"),
    "sm_pidfc_sign": ("gain", "lam", "n2_over_n1", "s_scale", "sdot_scale"),
    "sm_pidfc_exp": ("gain", "lam", "n2_over_n1", "s_scale", "sdot_scale", "alpha"),
    "sm_pidfc_fixed": ("gain", "lam", "n2_over_n1", "alpha"),  # kfuzz 0.5: folded in gain
}

ESTIMATORS: dict[str, dict[str, Any]] = {
    "model + bias (tuned with)": {"velocity_estimator": "model", "velocity_bandwidth_hz": 8.0,
                                  "velocity_start_bandwidth_hz": 30.0,
                                  "velocity_start_s": 0.2, "compensate_bias": True},
    "model, no bias": {"velocity_estimator": "model", "velocity_bandwidth_hz": 8.0,
                       "velocity_start_bandwidth_hz": 30.0, "velocity_start_s": 0.2,
                       "compensate_bias": False},
    "alpha-beta 40 Hz": {"velocity_estimator": "alpha_beta", "velocity_bandwidth_hz": 40.0,
                         "compensate_bias": False},
}
TUNED_WITH = "model + bias (tuned with)"


@dataclass(frozen=True)
class PlantCase:
    """A case: the plant, the nominal model's error (None: the stated one), the current."""

    name: str
    plant: str
    nominal_error: float | None  # the controller's, not the plant's
    current: float = 0.0
    direction_deg: float = 0.0
    trajectory: Trajectory = Trajectory()


DESIGN = (PlantCase("cylinder +30 %, 0.2 m/s", "cylinder", 0.3, 0.2),
          PlantCase("paper +30 %, 0.2 m/s", "paper", 0.3, 0.2))
HELD_OUT = (PlantCase("cylinder -30 %, 0.2 m/s", "cylinder", -0.3, 0.2),
            PlantCase("paper, stated error, 0.5 m/s at 135 deg", "paper", None, 0.5, 135.0),
            PlantCase("cylinder +30 %, fast ref A=(0.8, 0.4) T=6 s", "cylinder", 0.3, 0.2,
                      0.0, Trajectory(amplitude1=0.8, amplitude2=0.4, period=6.0)),
            PlantCase("cylinder +30 %, 5 s circle", "cylinder", 0.3, 0.2, 0.0,
                      Trajectory(period=5.0)))


def knob_value(name: str, u: float) -> float:
    low, high, _ = KNOBS[name]
    return float(math.exp(math.log(low) + min(max(u, 0.0), 1.0) * math.log(high / low)))


def knob_position(name: str, value: float) -> float:
    low, high, _ = KNOBS[name]
    return math.log(value / low) / math.log(high / low)


def law_params(law: str, knobs: dict[str, float]) -> LawParams:
    """The procedure's gains for ``law``, with ``knobs`` applied."""
    base = default_law_params(law)
    g = knobs["gain"]
    n1 = (base.n1[0] * g, base.n1[1] * g)
    ratio = knobs.get("n2_over_n1", KNOBS["n2_over_n1"][2])
    fuzzy = FuzzyScaling(knobs.get("s_scale", base.fuzzy.s_scale),
                         knobs.get("sdot_scale", base.fuzzy.sdot_scale))
    return replace(base, law=law, lam=(knobs["lam"], knobs["lam"]),
                   smc_gain=(base.smc_gain[0] * g, base.smc_gain[1] * g), n1=n1,
                   n2=(n1[0] * ratio, n1[1] * ratio), fuzzy=fuzzy,
                   alpha=knobs.get("alpha", base.alpha), phi=knobs.get("phi", base.phi))


def run(law: LawParams, case: PlantCase, estimator: str, duration: float) -> dict[str, Any]:
    nominal = Case("x", case.plant, case.nominal_error).nominal()  # type: ignore[arg-type]
    ctrl = replace(ControllerConfig(), law=law, nominal=nominal, trajectory=case.trajectory,
                   **ESTIMATORS[estimator])
    plant = PlantConfig(model=case.plant,  # type: ignore[arg-type]
                        current=CurrentConfig(speed=case.current,
                                              direction_deg=case.direction_deg))
    m = metrics_of(simulate(ctrl, plant, duration, "encoder"))
    error = m["percent_tracking_error"]
    tv = m["chattering_tv_nm_per_s"]
    ok = math.isfinite(error) and math.isfinite(tv)
    return {"error": error if ok else 1e3, "tv": tv if ok else 1e6,
            "tv_steady": m["chattering_tv_steady_nm_per_s"],
            "max_error_mrad": 1e3 * max(m["max_error_rad"]),
            "max_error_steady_mrad": (None if m["max_error_steady_rad"] is None
                                      else 1e3 * max(m["max_error_steady_rad"]))}


def tune(law: str, budget: int, duration: float) -> dict[str, Any]:
    names = LAW_KNOBS[law]
    evaluations: list[dict[str, Any]] = []
    memo: dict[tuple[float, ...], dict[str, Any]] = {}

    def evaluate(u: np.ndarray) -> dict[str, Any]:
        key = tuple(float(v) for v in u)
        if key not in memo:
            knobs = {n: knob_value(n, v) for n, v in zip(names, key, strict=True)}
            cases = [run(law_params(law, knobs), c, TUNED_WITH, duration) for c in DESIGN]
            objective = float(np.mean([math.log10(max(c["error"], 1e-6)) for c in cases]))
            worst_tv = max(c["tv"] for c in cases)
            memo[key] = {"knobs": knobs, "u": list(key), "objective": objective,
                         "worst_tv": worst_tv, "cases": cases}
            evaluations.append(memo[key])
            print(f"  {law} #{len(evaluations)}: "
                  + ", ".join(f"{n} {v:.4g}" for n, v in knobs.items())
                  + f" -> {np.mean([c['error'] for c in cases]):.4f} %, TV {worst_tv:.1f}",
                  file=sys.stderr, flush=True)
        return memo[key]

    start = np.array([knob_position(n, KNOBS[n][2]) for n in names])
    minimize(lambda u: evaluate(u)["objective"], start, method="COBYLA",
             bounds=Bounds(np.zeros(len(names)), np.ones(len(names))),
             constraints=[{"type": "ineq", "fun": lambda u: math.log10(TV_BUDGET)
                           - math.log10(max(evaluate(u)["worst_tv"], 1e-9))}],
             options={"maxiter": budget, "rhobeg": 0.25})
    feasible = [e for e in evaluations if e["worst_tv"] <= TV_BUDGET]
    best = (min(feasible, key=lambda e: e["objective"]) if feasible
            else min(evaluations, key=lambda e: e["worst_tv"]))
    at_bound = [n for n, v in zip(names, best["u"], strict=True) if v < 0.02 or v > 0.98]
    return {"law": law, "evaluations": len(evaluations), "within_budget": bool(feasible),
            "best": best, "at_bound": at_bound, "trace": evaluations}


def evaluate_tuned(law: str, tuned: dict[str, Any], duration: float) -> dict[str, Any]:
    """Every case with every estimator; the design cases with the tuning's estimator are
    the tuning's own runs (deterministic: a re-run gives the same bits)."""
    params = law_params(law, tuned["best"]["knobs"])
    out = {}
    for est in ESTIMATORS:
        out[est] = {c.name: (tuned["best"]["cases"][i] if est == TUNED_WITH and i < len(DESIGN)
                             else run(params, c, est, duration))
                    for i, c in enumerate((*DESIGN, *HELD_OUT))}
    return out


def cell(m: dict[str, Any]) -> str:
    steady = "-" if m["tv_steady"] is None else f"{m['tv_steady']:.1f}"
    return f"{m['error']:.3f} % / {m['max_error_mrad']:.2f} / {m['tv']:.1f} ({steady})"


def render(results: dict[str, Any], budget: int, duration: float) -> str:
    cases = [c.name for c in (*DESIGN, *HELD_OUT)]
    lines = [f"### Tuned by COBYLA, {budget} evaluations per law, TV <= {TV_BUDGET:g} N m/s on "
             "the design set", "",
             "| law | tuned knobs | at a bound | " + " | ".join(
                 f"{n} ({'design' if i < len(DESIGN) else 'held out'})"
                 for i, n in enumerate(cases)) + " |",
             "|---|---|---|" + "---|" * len(cases)]
    for law, r in results.items():
        knobs = ", ".join(f"{k} {v:.3g}" for k, v in r["tuned"]["best"]["knobs"].items())
        if not r["tuned"]["within_budget"]:
            knobs += " (none within the budget)"
        cells = [cell(r["evaluated"][TUNED_WITH][c]) for c in cases]
        lines.append(f"| {law} | {knobs} | {', '.join(r['tuned']['at_bound']) or 'none'} | "
                     + " | ".join(cells) + " |")
    lines += ["", "Cells: tracking error % / max |e| [mrad] / torque TV [N m/s] (whole run; "
              f"after 2 s in brackets), {duration:g} s runs, HIL sensing path.", "",
              "### Ablation at the tuned gains (not re-tuned): mean over all six cases", "",
              "| law | " + " | ".join(ESTIMATORS) + " |", "|---|" + "---|" * len(ESTIMATORS)]
    for law, r in results.items():
        row = []
        for est in ESTIMATORS:
            ms = list(r["evaluated"][est].values())
            row.append(f"{np.mean([m['error'] for m in ms]):.3f} % / "
                       f"{np.mean([m['tv'] for m in ms]):.1f} (max {max(m['tv'] for m in ms):.1f})")
        lines.append(f"| {law} | " + " | ".join(row) + " |")
    lines += ["", "Cells: mean tracking error % / mean torque TV [N m/s] (max over the cases).",
              ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget", type=int, default=30, help="evaluations per law")
    ap.add_argument("--laws", nargs="+", choices=LAWS, default=list(LAWS))
    ap.add_argument("--duration", type=float, default=DURATION_S, help="seconds per run")
    ap.add_argument("--out", default="results/fair")
    args = ap.parse_args(argv)
    if args.budget < 2 or not args.duration > 0:
        print("fair_compare: --budget must be >= 2 (COBYLA needs a start and a step) and "
              "--duration > 0",
              file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    for law in args.laws:
        t0 = time.perf_counter()
        tuned = tune(law, args.budget, args.duration)
        results[law] = {"tuned": tuned, "evaluated": evaluate_tuned(law, tuned, args.duration),
                        "params": asdict(law_params(law, tuned["best"]["knobs"])),
                        "wall_s": time.perf_counter() - t0}
        (out / "fair.json").write_text(json.dumps(results, indent=1, default=str))
        (out / "fair.md").write_text(render(results, args.budget, args.duration))
        print(f"{law}: {tuned['evaluations']} evaluations, {results[law]['wall_s']:.0f} s",
              file=sys.stderr, flush=True)
    print(render(results, args.budget, args.duration))
    return 0


if __name__ == "__main__":
    sys.exit(main())
