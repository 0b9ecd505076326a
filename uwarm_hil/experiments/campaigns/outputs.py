"""A campaign folder: the scenario table, summary.json, plots and the HTML report.

The table is Parquet when pyarrow is importable, else CSV (same columns, a row per scenario).
"""

from __future__ import annotations

import base64
import csv
import html
import math
from pathlib import Path
from typing import Any

import numpy as np

from uwarm_hil.experiments.campaigns.spec import Spec

PERCENTILES = (5, 25, 50, 75, 95, 99)
SUMMARY_METRICS = ("percent_tracking_error", "max_error_rad", "chattering_tv_nm_per_s",
                   "torque_hf_power_fraction", "saturation_time_s", "lyapunov_violation_rate")


def have_pyarrow() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def write_table(rows: list[dict[str, Any]], folder: Path) -> Path:
    rows = sorted(rows, key=lambda r: r["index"])
    if have_pyarrow():
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = folder / "scenarios.parquet"
        pq.write_table(pa.Table.from_pylist(rows), path)
        return path
    path = folder / "scenarios.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


def _parse(v: str) -> Any:
    if v in ("True", "False"):
        return v == "True"
    try:
        f = float(v)
    except ValueError:
        return v
    return int(f) if v.lstrip("-").isdigit() else f


def read_table(folder: Path) -> list[dict[str, Any]] | None:
    if (folder / "scenarios.parquet").exists() and have_pyarrow():
        import pyarrow.parquet as pq

        return pq.read_table(folder / "scenarios.parquet").to_pylist()
    if (folder / "scenarios.csv").exists():
        with (folder / "scenarios.csv").open() as fh:
            return [{k: _parse(v) for k, v in r.items()} for r in csv.DictReader(fh)]
    return None


def _stats(values: list[float]) -> dict[str, float]:
    a = np.array([v for v in values if isinstance(v, int | float) and math.isfinite(v)])
    if a.size == 0:
        return {}
    out = {f"p{p}": float(np.percentile(a, p)) for p in PERCENTILES}
    out.update(mean=float(a.mean()), max=float(a.max()))
    return out


def _failed(r: dict[str, Any], threshold: float) -> bool:
    e = r["percent_tracking_error"]
    return bool(r["diverged"]) or not math.isfinite(e) or e > threshold


def summarise(rows: list[dict[str, Any]], spec: Spec, spec_path: str,
              run_info: dict[str, Any]) -> dict[str, Any]:
    thr = spec.failure_threshold_percent
    laws = sorted({r["law.law"] for r in rows})
    groups = {"all": rows, **{law: [r for r in rows if r["law.law"] == law] for law in laws}}

    def err_key(r: dict[str, Any]) -> float:
        e = r["percent_tracking_error"]
        return math.inf if r["diverged"] or not math.isfinite(e) else e

    worst = sorted(rows, key=err_key, reverse=True)[:10]
    return {
        "name": spec.name, "spec": spec_path, "seed": spec.seed, "n": spec.n,
        "duration_s": spec.duration_s, "plant_model": spec.plant_model,
        "measurement": spec.measurement,
        "distributions": {f"{s}.{k}": d.describe() for s, k, d in spec.dists},
        "failure": {"definition": f"percent_tracking_error > {thr:g} % or diverged",
                    "threshold_percent": thr,
                    **{g: {"failures": sum(_failed(r, thr) for r in rs),
                           "rate": sum(_failed(r, thr) for r in rs) / len(rs)}
                       for g, rs in groups.items()}},
        "percentiles": {g: {m: _stats([r[m] for r in rs]) for m in SUMMARY_METRICS}
                        for g, rs in groups.items()},
        "diverged": sum(bool(r["diverged"]) for r in rows),
        "worst": [{"index": r["index"], "law": r["law.law"],
                   "percent_tracking_error": r["percent_tracking_error"],
                   "chattering_tv_nm_per_s": r["chattering_tv_nm_per_s"],
                   "command": f"uwarm-hil campaign {spec_path} --only {r['index']}"}
                  for r in worst],
        "run": run_info,
    }


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<figure><img alt="{html.escape(path.name)}" src="data:image/png;base64,{data}">' \
           f"<figcaption>{html.escape(path.name)}</figcaption></figure>"


def _table(header: list[str], rows: list[list[Any]]) -> str:
    def cell(v: Any) -> str:
        return f"{v:.4g}" if isinstance(v, float) else html.escape(str(v))

    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def render_html(folder: Path, summary: dict[str, Any]) -> Path:
    """One self-contained page (PNGs embedded) for a campaign folder."""
    parts = [f"<h1>Campaign {html.escape(summary['name'])}</h1>",
             f"<p>{summary['n']} scenarios of {summary['duration_s']:g} s, seed "
             f"{summary['seed']}, {html.escape(summary['plant_model'])} plant, "
             f"{html.escape(summary['measurement'])} measurement. Spec: "
             f"<code>{html.escape(summary['spec'])}</code>. Run: "
             f"{html.escape(str(summary['run'].get('where', '')))}, "
             f"{summary['run'].get('wall_time_s', 0):.1f} s wall.</p>",
             "<h2>Drawn parameters</h2>",
             _table(["parameter", "distribution"], [[k, v] for k, v in
                                                     summary["distributions"].items()])]
    fail = summary["failure"]
    parts += [f"<h2>Failures ({html.escape(fail['definition'])})</h2>",
              _table(["group", "failures", "rate"],
                     [[g, v["failures"], v["rate"]] for g, v in fail.items()
                      if isinstance(v, dict)])]
    for group, metrics in summary["percentiles"].items():
        cols = ["metric", *[f"p{p}" for p in PERCENTILES], "mean", "max"]
        parts += [f"<h2>Percentiles: {html.escape(group)}</h2>",
                  _table(cols, [[m, *[s.get(c, "") for c in cols[1:]]]
                                for m, s in metrics.items()])]
    parts += ["<h2>Worst ten (re-run any alone with its command)</h2>",
              _table(["index", "law", "error %", "TV N m/s", "command"],
                     [[w["index"], w["law"], w["percent_tracking_error"],
                       w["chattering_tv_nm_per_s"], w["command"]] for w in summary["worst"]])]
    parts += ["<h2>Plots</h2>", *[_img(p) for p in sorted(folder.glob("*.png"))]]
    style = ("body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:"
             "collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px}"
             "img{max-width:100%}")
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>Campaign "
            f"{html.escape(summary['name'])}</title><style>{style}</style></head><body>"
            + "".join(parts) + "</body></html>")
    path = folder / "report.html"
    path.write_text(page)
    return path
