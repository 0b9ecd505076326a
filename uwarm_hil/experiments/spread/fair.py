"""The fair comparison's pieces (tools/fair_compare.py drives them): the design and
held-out cases, the multi-start COBYLA tuning, the evaluation at the tuned gains and the
tables.  Every run goes through the compiled loop (``uwarm_hil.experiments.spread.run``)."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import Bounds, minimize
from scipy.stats import qmc

from controller.laws import LawParams
from controller.trajectory import Trajectory
from plant_emulator.physics.arm import PlantConfig
from plant_emulator.physics.current import CurrentConfig
from uwarm_hil.experiments.evaluation import Case
from uwarm_hil.experiments.spread.laws import (
    ESTIMATORS,
    KNOBS,
    LAW_KNOBS,
    TUNED_WITH,
    controller_config,
    knob_position,
    knob_value,
    law_params,
)
from uwarm_hil.experiments.spread.run import Scenario, simulate_spread
from uwarm_hil.simulation.metrics import STEADY_AFTER_S

TV_BUDGET = 10.0  # [N m/s], whole run, every design case
DURATION_S = 10.0
SOBOL_SEED = 25  # the starts after the first


@dataclass(frozen=True)
class PlantCase:
    """A case: the plant, the nominal model's error (None: the stated one), the current."""

    name: str
    plant: str
    nominal_error: float | None  # the controller's, not the plant's
    current: float = 0.0
    direction_deg: float = 0.0
    trajectory: Trajectory = Trajectory()

    def scenario(self, law: LawParams, estimator: str) -> Scenario:
        nominal = Case("x", self.plant, self.nominal_error).nominal()  # type: ignore[arg-type]
        plant = PlantConfig(model=self.plant,  # type: ignore[arg-type]
                            current=CurrentConfig(speed=self.current,
                                                  direction_deg=self.direction_deg))
        return Scenario(controller_config(law, nominal, self.trajectory, estimator), plant)


DESIGN = (PlantCase("cylinder +30 %, 0.2 m/s", "cylinder", 0.3, 0.2),
          PlantCase("paper +30 %, 0.2 m/s", "paper", 0.3, 0.2))
HELD_OUT = (PlantCase("cylinder -30 %, 0.2 m/s", "cylinder", -0.3, 0.2),
            PlantCase("paper, stated error, 0.5 m/s at 135 deg", "paper", None, 0.5, 135.0),
            PlantCase("cylinder +30 %, fast ref A=(0.8, 0.4) T=6 s", "cylinder", 0.3, 0.2,
                      0.0, Trajectory(amplitude1=0.8, amplitude2=0.4, period=6.0)),
            PlantCase("cylinder +30 %, 5 s circle", "cylinder", 0.3, 0.2, 0.0,
                      Trajectory(period=5.0)))


def _row(m: dict[str, Any]) -> dict[str, Any]:
    error = m["percent_tracking_error"]
    tv = m["chattering_tv_nm_per_s"]
    ok = math.isfinite(error) and math.isfinite(tv)
    steady = m["max_error_steady_rad"]
    return {"error": error if ok else 1e3, "tv": tv if ok else 1e6,
            "tv_steady": m["chattering_tv_steady_nm_per_s"],
            "max_error_mrad": 1e3 * max(m["max_error_rad"]),
            "max_error_steady_mrad": None if steady is None else 1e3 * max(steady)}


def run_cases(law: LawParams, cases: Sequence[PlantCase], estimator: str,
              duration: float) -> list[dict[str, Any]]:
    return [_row(m) for m in simulate_spread([c.scenario(law, estimator) for c in cases],
                                             duration)]


def starts(law: str, n: int) -> list[np.ndarray]:
    """The defaults, then n - 1 points of a scrambled Sobol sequence in the unit box."""
    names = LAW_KNOBS[law]
    first = np.array([knob_position(k, KNOBS[k][2]) for k in names])
    if n <= 1:
        return [first]
    sobol = qmc.Sobol(len(names), scramble=True, seed=SOBOL_SEED).random(n - 1)
    return [first, *sobol]


def tune(law: str, n_starts: int, budget: int, duration: float) -> dict[str, Any]:
    """COBYLA from each start with ``budget`` evaluations; the best feasible point overall."""
    names = LAW_KNOBS[law]
    evaluations: list[dict[str, Any]] = []
    runs = []
    for si, u0 in enumerate(starts(law, n_starts)):
        mine: list[dict[str, Any]] = []
        memo: dict[tuple[float, ...], dict[str, Any]] = {}

        def evaluate(u: np.ndarray, si: int = si, mine: list[dict[str, Any]] = mine,
                     memo: dict[tuple[float, ...], dict[str, Any]] = memo) -> dict[str, Any]:
            key = tuple(float(v) for v in u)
            if key not in memo:
                knobs = {n: knob_value(n, v) for n, v in zip(names, key, strict=True)}
                cases = run_cases(law_params(law, knobs), DESIGN, TUNED_WITH, duration)
                memo[key] = {"start": si, "knobs": knobs, "u": list(key),
                             "objective": float(np.mean([math.log10(max(c["error"], 1e-6))
                                                         for c in cases])),
                             "mean_error": float(np.mean([c["error"] for c in cases])),
                             "worst_tv": max(c["tv"] for c in cases), "cases": cases}
                mine.append(memo[key])
                evaluations.append(memo[key])
            return memo[key]

        minimize(lambda u, f=evaluate: f(u)["objective"], u0, method="COBYLA",
                 bounds=Bounds(np.zeros(len(names)), np.ones(len(names))),
                 constraints=[{"type": "ineq", "fun": lambda u, f=evaluate: math.log10(
                     TV_BUDGET) - math.log10(max(f(u)["worst_tv"], 1e-9))}],
                 options={"maxiter": budget, "rhobeg": 0.25})
        best = _best(mine)
        runs.append({"start": si, "u0": [float(v) for v in u0], "evaluations": len(mine),
                     "feasible": best["worst_tv"] <= TV_BUDGET, "best": best})
        print(f"  {law} start {si}: {len(mine)} evaluations, best {best['mean_error']:.4f} % "
              f"at TV {best['worst_tv']:.1f} ("
              + ", ".join(f"{k} {v:.3g}" for k, v in best["knobs"].items()) + ")",
              file=sys.stderr, flush=True)
    best = _best(evaluations)
    at_bound = [n for n, v in zip(names, best["u"], strict=True) if v < 0.02 or v > 0.98]
    return {"law": law, "evaluations": len(evaluations),
            "within_budget": best["worst_tv"] <= TV_BUDGET, "best": best,
            "at_bound": at_bound, "starts": runs, "trace": evaluations}


def _best(evaluations: Sequence[dict[str, Any]]) -> dict[str, Any]:
    feasible = [e for e in evaluations if e["worst_tv"] <= TV_BUDGET]
    return (min(feasible, key=lambda e: e["objective"]) if feasible
            else min(evaluations, key=lambda e: e["worst_tv"]))


def evaluate_tuned(law: str, knobs: dict[str, float], duration: float
                   ) -> dict[str, dict[str, dict[str, Any]]]:
    """Every case with every estimator at the tuned knobs."""
    params = law_params(law, knobs)
    cases = (*DESIGN, *HELD_OUT)
    return {est: dict(zip((c.name for c in cases), run_cases(params, cases, est, duration),
                          strict=True)) for est in ESTIMATORS}


def with_operating_point(results: dict[str, Any], duration: float) -> dict[str, Any]:
    """``results`` and the hand-tuned operating point (configs/operating-point.toml), run
    through the same cases: not tuned here, shown for comparison."""
    from uwarm_hil.experiments.spread.campaign import OPERATING_POINT, OPERATING_POINT_LABEL

    evaluated = evaluate_tuned("sm_pidfc_exp", OPERATING_POINT, duration)
    design = [evaluated[TUNED_WITH][c.name] for c in DESIGN]
    return {**results, OPERATING_POINT_LABEL: {
        "knobs": OPERATING_POINT, "at_bound": [], "evaluated": evaluated,
        "within_budget": max(m["tv"] for m in design) <= TV_BUDGET}}


def cell(m: dict[str, Any]) -> str:
    steady = "-" if m["tv_steady"] is None else f"{m['tv_steady']:.1f}"
    return f"{m['error']:.3f} % / {m['max_error_mrad']:.2f} / {m['tv']:.1f} ({steady})"


def render(results: dict[str, Any], n_starts: int, budget: int, duration: float) -> str:
    cases = [c.name for c in (*DESIGN, *HELD_OUT)]
    lines = [f"### Tuned by COBYLA, {n_starts} starts x {budget} evaluations per law, TV <= "
             f"{TV_BUDGET:g} N m/s on the design set", "",
             "| law | tuned knobs | at a bound | " + " | ".join(
                 f"{n} ({'design' if i < len(DESIGN) else 'held out'})"
                 for i, n in enumerate(cases)) + " |",
             "|---|---|---|" + "---|" * len(cases)]
    for law, r in results.items():
        knobs = ", ".join(f"{k} {v:.3g}" for k, v in r["knobs"].items())
        if not r["within_budget"]:
            knobs += (" (none within the budget)" if "starts" in r
                      else " (hand-tuned; over the budget)")
        cells = [cell(r["evaluated"][TUNED_WITH][c]) for c in cases]
        lines.append(f"| {law} | {knobs} | {', '.join(r['at_bound']) or 'none'} | "
                     + " | ".join(cells) + " |")
    lines += ["", "Cells: tracking error % / max |e| [mrad] / torque TV [N m/s] (whole run; "
              f"after {STEADY_AFTER_S:g} s in brackets), {duration:g} s runs, HIL sensing path.",
              "", render_starts(results), "",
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


def render_starts(results: dict[str, Any]) -> str:
    """Per law: how the starts ended (the spread a single start hides)."""
    lines = ["### The starts: the best feasible point of each", "",
             "| law | starts within the budget | design error of each start's best [%] "
             "(the tuned one first) | spread (max / min) | gain of each start's best |",
             "|---|---|---|---|---|"]
    for law, r in results.items():
        if "starts" not in r:
            continue
        ss = sorted(r["starts"], key=lambda s: (not s["feasible"], s["best"]["objective"]))
        feas = [s for s in ss if s["feasible"]]
        errors = ", ".join(f"{s['best']['mean_error']:.3f}" + ("" if s["feasible"] else "*")
                           for s in ss)
        best_errors = [s["best"]["mean_error"] for s in feas]
        spread = f"{max(best_errors) / min(best_errors):.2f}" if feas else "-"
        gains = ", ".join(f"{s['best']['knobs']['gain']:.3g}" for s in ss)
        lines.append(f"| {law} | {len(feas)} of {len(ss)} | {errors} | {spread} | {gains} |")
    lines += ["", "* : that start found no point within the budget (its lowest-TV point)."]
    return "\n".join(lines)
