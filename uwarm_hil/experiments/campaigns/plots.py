"""Campaign figures: metric distributions, error vs chattering by law, sensitivity."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLOURS = {"smc": "tab:red", "sm_pidfc_sign": "tab:orange", "sm_pidfc_exp": "tab:blue",
           "smc_boundary": "tab:purple", "sm_pidfc_fixed": "tab:green"}


def _ok(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in rows if not r["diverged"] and math.isfinite(r["percent_tracking_error"])]


def _laws(rows: list[dict[str, Any]]) -> list[str]:
    return sorted({r["law.law"] for r in rows})


def _positive(values: list[float]) -> np.ndarray:
    a = np.array(values, dtype=float)
    return np.where(a > 0, a, np.nan)


def distributions(rows: list[dict[str, Any]], path: Path) -> Path:
    rows = _ok(rows)
    metrics = [("percent_tracking_error", "tracking error [%]"),
               ("chattering_tv_nm_per_s", "torque TV [N m/s]"),
               ("max_error_rad", "max error [rad]"),
               ("torque_hf_power_fraction", "torque power above 50 Hz [fraction]")]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for ax, (key, label) in zip(axes.flat, metrics, strict=True):
        log = key != "torque_hf_power_fraction"
        allv = _positive([r[key] for r in rows]) if log else np.array([r[key] for r in rows])
        allv = allv[np.isfinite(allv)]
        if allv.size == 0:
            continue
        lo, hi = allv.min(), allv.max()
        bins = (np.geomspace(lo, hi * 1.0001, 40) if log and hi > lo
                else np.linspace(lo, hi + 1e-12, 40))
        for law in _laws(rows):
            v = np.array([r[key] for r in rows if r["law.law"] == law], dtype=float)
            ax.hist(v[np.isfinite(v)], bins=bins, histtype="step", lw=1.5, label=law,
                    color=COLOURS.get(law))
        if log:
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set(xlabel=label, ylabel="scenarios")
    axes.flat[0].legend(fontsize=8)
    fig.suptitle("Distributions per law")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def error_vs_tv(rows: list[dict[str, Any]], path: Path) -> Path:
    rows = _ok(rows)
    fig, ax = plt.subplots(figsize=(7, 5))
    for law in _laws(rows):
        sel = [r for r in rows if r["law.law"] == law]
        ax.scatter(_positive([r["chattering_tv_nm_per_s"] for r in sel]),
                   _positive([r["percent_tracking_error"] for r in sel]), s=6, alpha=0.5,
                   label=law, color=COLOURS.get(law))
    ax.set(xscale="log", yscale="log", xlabel="torque total variation [N m/s]",
           ylabel="tracking error [%]", title="Error vs chattering, one dot per scenario")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _ranks(a: np.ndarray) -> np.ndarray:
    order = np.argsort(a, kind="stable")
    r = np.empty(len(a))
    r[order] = np.arange(len(a))
    return r


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return 0.0
    return float(np.corrcoef(_ranks(x), _ranks(y))[0, 1])


def sensitivity(rows: list[dict[str, Any]], params: list[str], path: Path
                ) -> dict[str, dict[str, float]]:
    """Spearman rank correlation of tracking error with each drawn parameter, per law."""
    rows = _ok(rows)
    params = [p for p in params if p != "law.law"]
    laws = _laws(rows)
    table: dict[str, dict[str, float]] = {}
    for law in laws:
        sel = [r for r in rows if r["law.law"] == law]
        y = np.array([r["percent_tracking_error"] for r in sel], dtype=float)
        table[law] = {p: spearman(np.array([r[p] for r in sel], dtype=float), y)
                      for p in params}
    fig, ax = plt.subplots(figsize=(max(6.0, 0.5 * len(params) + 2), 4.5))
    width = 0.8 / max(1, len(laws))
    xs = np.arange(len(params))
    for i, law in enumerate(laws):
        ax.bar(xs + i * width, [table[law][p] for p in params], width, label=law,
               color=COLOURS.get(law))
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xticks(xs + 0.4 - width / 2, params, rotation=60, ha="right", fontsize=8)
    ax.set(ylabel="Spearman rank correlation with error", ylim=(-1, 1),
           title="Sensitivity of tracking error to each drawn parameter")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return table
