"""The spread campaign: every law, with its tuned gains, on every draw of ``draws``.

Each (draw, law) is one closed-loop run of ``duration`` s on the HIL sensing path with the
estimator the law was tuned with, through the compiled loop in chunks; a progress line per
chunk (done, rate, time left).  Rows: the draw's columns and the run's metrics; the summary:
per law (and per law and reference shape) p50 / p95 / max of the tracking error, of the
steady-state TV (after ``STEADY_AFTER_S``), of the whole-run TV and of the max |e|, and the
share of draws within the operating point's target (error <= 0.1 %, steady TV <= 10 N m/s).
"""

from __future__ import annotations

import csv
import gzip
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controller.laws import LawParams
from uwarm_hil.experiments.spread import draws as D
from uwarm_hil.experiments.spread.laws import TUNED_WITH, controller_config, law_params
from uwarm_hil.experiments.spread.run import Scenario, simulate_spread

TARGET_ERROR = 0.1  # [%]
TARGET_TV = 10.0  # [N m/s], steady state
METRICS = ("error", "tv_steady", "tv", "max_error_mrad", "max_error_steady_mrad", "eq27_rate",
           "hf")


# the hand-tuned operating point (configs/operating-point.toml) in knobs: x 3, lambda 15,
# alpha 0.08, N2 = 2 N1, the default fuzzy scalings
OPERATING_POINT = {"gain": 3.0, "lam": 15.0, "n2_over_n1": 2.0, "s_scale": 0.5,
                   "sdot_scale": 5.0, "alpha": 0.08}
OPERATING_POINT_LABEL = "sm_pidfc_exp@operating-point"


def law_of(label: str) -> str:
    """A run's label is its law, or law@variant (the same law with other knobs)."""
    return label.split("@")[0]


def load_tuned(path: Path) -> dict[str, dict[str, float]]:
    """label -> its knobs: each law's from tools/fair_compare.py's tuned.json, and the
    hand-tuned operating point."""
    tuned = {law: r["knobs"] for law, r in json.loads(path.read_text()).items()}
    return {**tuned, OPERATING_POINT_LABEL: OPERATING_POINT}


def scenario(row: dict[str, Any], law: LawParams, estimator: str = TUNED_WITH) -> Scenario:
    return Scenario(controller_config(law, D.nominal(), D.trajectory_of(row), estimator),
                    D.plant_of(row))


def _result(row: dict[str, Any], law: str, m: dict[str, Any]) -> dict[str, Any]:
    steady = m["max_error_steady_rad"]
    return {**row, "law": law, "error": m["percent_tracking_error"],
            "tv": m["chattering_tv_nm_per_s"], "tv_steady": m["chattering_tv_steady_nm_per_s"],
            "max_error_mrad": 1e3 * max(m["max_error_rad"]),
            "max_error_steady_mrad": None if steady is None else 1e3 * max(steady),
            "hf": m["torque_hf_power_fraction"], "saturation_s": m["saturation_time_s"],
            "eq27_rate": m["lyapunov_violation_rate"],
            "diverged": m["diverged"] or m["non_finite"]}


def run_rows(rows: Sequence[dict[str, Any]], laws: dict[str, dict[str, float]],
             duration: float, chunk: int = 250, label: str = "spread",
             cycle: bool = False, workers: int = 1) -> list[dict[str, Any]]:
    """Every law on every row (``cycle``: row k with law k mod the number of laws only);
    results in (row, law) order.  ``workers`` > 1: chunks in that many processes."""
    names = list(laws)
    jobs = ([(row, names[row["draw"] % len(names)]) for row in rows] if cycle
            else [(row, law) for row in rows for law in laws])
    params = {label: law_params(law_of(label), knobs) for label, knobs in laws.items()}
    parts = [[(r, law, params[law]) for r, law in jobs[i:i + chunk]]
             for i in range(0, len(jobs), chunk)]
    out: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    c0 = time.process_time()

    def progress() -> None:
        wall = time.perf_counter() - t0
        left = wall / len(out) * (len(jobs) - len(out))
        print(f"{label}: {len(out)} / {len(jobs)} runs, {wall:.0f} s wall, "
              f"{time.process_time() - c0:.0f} s CPU here, {len(out) / wall:.1f} runs/s, "
              f"~{left / 60:.1f} min left", file=sys.stderr, flush=True)

    if workers <= 1:
        for part in parts:
            out += _run_part((part, duration))
            progress()
        return out
    from uwarm_hil.experiments.pool import interruptible_pool

    with interruptible_pool(workers) as pool:
        for done in pool.map(_run_part, [(part, duration) for part in parts]):
            out += done
            progress()
    return out


def _run_part(job: tuple[list[tuple[dict[str, Any], str, LawParams]], float]
              ) -> list[dict[str, Any]]:
    part, duration = job
    metrics = simulate_spread([scenario(r, p) for r, _, p in part], duration)
    return [_result(r, law, m) for (r, law, _), m in zip(part, metrics, strict=True)]


def percentiles(values: Sequence[float]) -> dict[str, float]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if not v.size:
        return {"p50": math.nan, "p95": math.nan, "max": math.nan}
    return {"p50": float(np.percentile(v, 50)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def _group(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in results if r["error"] <= TARGET_ERROR and r["tv_steady"] is not None
          and r["tv_steady"] <= TARGET_TV]
    return {"n": len(results), **{m: percentiles([r[m] for r in results]) for m in METRICS},
            "within_target": len(ok), "diverged": sum(bool(r["diverged"]) for r in results),
            "saturated": sum(r["saturation_s"] > 0 for r in results),
            "worst_draw": int(max(results, key=lambda r: r["error"])["draw"])}


def summarise(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    laws = list(dict.fromkeys(r["law"] for r in results))
    out: dict[str, Any] = {}
    for law in laws:
        mine = [r for r in results if r["law"] == law]
        out[law] = {"all": _group(mine),
                    **{ref: _group([r for r in mine if r["reference"] == ref])
                       for ref in D.REFERENCES if any(r["reference"] == ref for r in mine)}}
    return out


def paired(results: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """Each law against the first, draw by draw, when every law ran on the same draws: the
    share of draws on which it tracks better, and the error ratio's p5 / p50 / p95."""
    by: dict[str, dict[int, float]] = {}
    for r in results:
        by.setdefault(r["law"], {})[r["draw"]] = r["error"]
    laws = list(by)
    if len(laws) < 2 or any(by[law].keys() != by[laws[0]].keys() for law in laws):
        return None
    base = by[laws[0]]
    out = {}
    for law in laws[1:]:
        ratio = np.array([by[law][k] / base[k] for k in base])
        out[law] = {"better": float(np.mean(ratio < 1.0)),
                    "ratio": [float(v) for v in np.percentile(ratio, [5, 50, 95])]}
    return {"against": laws[0], "laws": out}


def write_rows(path: Path, results: Sequence[dict[str, Any]]) -> None:
    with gzip.open(path, "wt", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(results[0]))
        w.writeheader()
        w.writerows(results)


def read_rows(path: Path) -> list[dict[str, Any]]:
    def value(v: str) -> Any:
        if v in ("", "None"):
            return None
        if v in ("True", "False"):
            return v == "True"
        try:
            return int(v)
        except ValueError:
            try:
                return float(v)
            except ValueError:
                return v

    with gzip.open(path, "rt", newline="") as f:
        return [{k: value(v) for k, v in row.items()} for row in csv.DictReader(f)]
