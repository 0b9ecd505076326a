"""The fair comparison: every law tuned by one procedure, then evaluated off its design case.

Procedure (the same for every law): on the design case (paper plant, stated model error,
the paper's reference) and a given sensing path, run a small grid over the gain scale
(x SCALES of the default switching/linear gains), the surface slope lambda (LAMS) and, for
laws that have one, the width of their smooth switch (boundary layer phi, exp alpha); keep
the candidate with the lowest tracking error whose torque total variation is <= the
budget (if none is, the one with the lowest variation, flagged).  Then run that one
candidate unchanged on the evaluation cases.  Nothing is tuned per evaluation case.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from typing import Any

from controller.config import ControllerConfig
from controller.laws import LawParams
from controller.trajectory import Trajectory
from plant_emulator.physics.arm import PlantConfig
from plant_emulator.physics.current import CurrentConfig
from uwarm_hil.experiments.evaluation import Case, run_case
from uwarm_hil.experiments.experiment import default_law_params
from uwarm_hil.experiments.gains import scaled_gains
from uwarm_hil.experiments.pool import interruptible_pool, map_with_progress
from uwarm_hil.simulation.batch import jit
from uwarm_hil.simulation.batch.sim import Case as BatchCase
from uwarm_hil.simulation.batch.sim import simulate_batch
from uwarm_hil.simulation.closed_loop import Measurement
from uwarm_hil.simulation.metrics import STEADY_AFTER_S

COMPARED_LAWS = ("smc", "smc_boundary", "sm_pidfc_sign", "sm_pidfc_exp", "sm_pidfc_fixed")
SCALES = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
LAMS = (10.0, 30.0)
WIDTHS: dict[str, tuple[str, tuple[float, ...]]] = {
    "smc_boundary": ("phi", (0.01, 0.03, 0.1, 0.3)),
    "sm_pidfc_exp": ("alpha", (0.005, 0.02, 0.08)),
    "sm_pidfc_fixed": ("alpha", (0.005, 0.02, 0.08)),
}
TV_BUDGET = 10.0  # [N m/s], the operating point's chattering bound

DESIGN = Case("design")
EVALUATION = (
    DESIGN,
    Case("fast reference", trajectory=Trajectory(amplitude1=0.8, amplitude2=0.4, period=6.0)),
    Case("cylinder plant", plant="cylinder"),
    Case("paper, +-30 %", nominal_error=0.3),
    Case("cylinder, +-30 %", plant="cylinder", nominal_error=0.3),
    Case("paper, +-30 %, 0.2 m/s", nominal_error=0.3, current=0.2),
    Case("cylinder, +-30 %, 0.2 m/s", plant="cylinder", nominal_error=0.3, current=0.2),
)


def candidates(law: str) -> list[tuple[dict[str, float], LawParams]]:
    """(the knobs, the parameters) for every grid point of ``law``."""
    base = default_law_params(law)
    width_name, widths = WIDTHS.get(law, ("", (0.0,)))
    out = []
    for scale in SCALES:
        for lam in LAMS:
            for width in widths:
                p = replace(scaled_gains(base, law, scale), lam=(lam, lam))
                knobs = {"scale": scale, "lam": lam}
                if width_name == "phi":
                    p = replace(p, phi=width)
                elif width_name == "alpha":
                    p = replace(p, alpha=width)
                if width_name:
                    knobs[width_name] = width
                out.append((knobs, p))
    return out


def _run(job: tuple[LawParams, Case, Measurement, float]) -> dict[str, Any]:
    law, case, measurement, duration = job
    m = run_case(law, case, measurement, duration)
    steady = m["max_error_steady_rad"]
    return {"error": m["percent_tracking_error"], "tv": m["chattering_tv_nm_per_s"],
            "tv_steady": m["chattering_tv_steady_nm_per_s"],
            "hf": m["torque_hf_power_fraction"], "max_error_mrad": 1e3 * max(m["max_error_rad"]),
            "max_error_steady_mrad": None if steady is None else 1e3 * max(steady)}


def _batch_metrics(m: dict[str, Any]) -> dict[str, Any]:
    return {"error": m["percent_tracking_error"], "tv": m["chattering_tv_nm_per_s"],
            "tv_steady": m["chattering_tv_steady_nm_per_s"],
            "hf": m["torque_hf_power_fraction"], "max_error_mrad": 1e3 * max(m["max_error_rad"]),
            "max_error_steady_mrad": None}  # the batch keeps no steady-state max |e|


def run_jobs(jobs: list[tuple[LawParams, Case, Measurement, float]], workers: int,
             what: str) -> list[dict[str, Any]]:
    """Every job's metrics, in order: through the compiled batch simulator where numba is
    installed (each run the scalar simulation's trajectory to the bit; one process), else
    the scalar simulation in ``workers`` processes."""
    if not jit.AVAILABLE:
        with interruptible_pool(workers) as pool:
            return map_with_progress(pool, _run, jobs, what)
    groups: dict[tuple[str, Measurement, float], list[int]] = {}
    for i, (_, case, sensing, length) in enumerate(jobs):
        groups.setdefault((case.plant, sensing, length), []).append(i)
    out: list[dict[str, Any]] = [{} for _ in jobs]
    for (_, measurement, duration), rows in groups.items():
        cases = []
        for i in rows:
            law, case = jobs[i][0], jobs[i][1]
            ctrl = replace(ControllerConfig(), law=law, nominal=case.nominal(),
                           trajectory=case.trajectory)
            plant = PlantConfig(model=case.plant, current=CurrentConfig(speed=case.current))
            cases.append(BatchCase(ctrl, plant, measurement))
        metrics = simulate_batch(cases, duration, engine="numba").metrics
        for i, m in zip(rows, metrics, strict=True):
            out[i] = _batch_metrics(m)
    return out


def pick(points: list[dict[str, Any]], budget: float) -> dict[str, Any]:
    within = [p for p in points if p["tv"] <= budget]
    if within:
        return {**min(within, key=lambda p: p["error"]), "within_budget": True}
    return {**min(points, key=lambda p: p["tv"]), "within_budget": False}


def compare(measurement: Measurement, duration: float, budget: float = TV_BUDGET,
            laws: tuple[str, ...] = COMPARED_LAWS, workers: int = 2) -> dict[str, Any]:
    grids = {law: candidates(law) for law in laws}
    jobs = [(p, DESIGN, measurement, duration) for law in laws for _, p in grids[law]]
    results = iter(run_jobs(jobs, workers, f"{measurement} tuning runs"))
    tuned: dict[str, Any] = {}
    for law in laws:
        points = [{**next(results), "knobs": k, "params": p} for k, p in grids[law]]
        best = pick(points, budget)
        tuned[law] = {"knobs": best["knobs"], "within_budget": best["within_budget"],
                      "params": best["params"],
                      "grid": [{"knobs": q["knobs"], "error": q["error"], "tv": q["tv"]}
                               for q in points]}
    ev_jobs = [(tuned[law]["params"], case, measurement, duration) for law in laws
               for case in EVALUATION]
    ev = iter(run_jobs(ev_jobs, workers, f"{measurement} evaluation runs"))
    for law in laws:
        tuned[law]["cases"] = {case.name: next(ev) for case in EVALUATION}
        tuned[law]["params"] = asdict(tuned[law]["params"])
    return {"measurement": measurement, "duration_s": duration, "tv_budget": budget,
            "design": DESIGN.describe(),
            "cases": {c.name: c.describe() for c in EVALUATION}, "laws": tuned}


def cell(m: dict[str, Any]) -> str:
    """error % / max |e| mrad / TV (whole run, steady state); '-' where a run has none."""
    steady = "-" if m.get("tv_steady") is None else f"{m['tv_steady']:.1f}"
    return (f"{m['error']:.3f} % / {m['max_error_mrad']:.2f} / {m['tv']:.1f} "
            f"({steady})")


def render_markdown(result: dict[str, Any]) -> str:
    laws = result["laws"]
    cases = list(result["cases"])
    lines = [f"### {result['measurement']} sensing, {result['duration_s']:g} s per run, "
             f"tuned for TV <= {result['tv_budget']:g} N m/s on: {result['design']}", "",
             "| law | tuned knobs | " + " | ".join(cases) + " |",
             "|---|---|" + "---|" * len(cases)]
    for law, r in laws.items():
        knobs = ", ".join(f"{k} {v:g}" for k, v in r["knobs"].items())
        if not r["within_budget"]:
            knobs += " (none within budget)"
        cells = [cell(r["cases"][c]) for c in cases]
        lines.append(f"| {law} | {knobs} | " + " | ".join(cells) + " |")
    lines += ["", "Cells: tracking error % / max |e| [mrad] / torque TV [N m/s] (whole run, "
              f"after {STEADY_AFTER_S:g} s). Cases: "
              + "; ".join(f"{k}: {v}" for k, v in result["cases"].items()) + ".", ""]
    return "\n".join(lines)
