"""The spread campaign's and the fair comparison's figures (PNG, for docs/)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uwarm_hil.experiments.spread.campaign import TARGET_ERROR, TARGET_TV
from uwarm_hil.experiments.spread.draws import REFERENCES

COLOURS = {"sm_pidfc_exp": "tab:blue", "sm_pidfc_fixed": "tab:orange",
           "smc_boundary": "tab:green", "sm_pidfc_sign": "tab:red", "smc": "tab:purple",
           "sm_pidfc_exp@operating-point": "black"}


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def spread_figures(rows: Sequence[dict[str, Any]], out: Path, stem: str = "spread") -> list[Path]:
    """Error against steady TV per law (every run a dot, the target box drawn), and the
    error's and steady TV's distribution per law and reference shape."""
    plt = _plt()
    laws = list(dict.fromkeys(r["law"] for r in rows))
    paths = []
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for law in laws:
        mine = [r for r in rows if r["law"] == law and r["tv_steady"] is not None]
        ax.scatter([r["tv_steady"] for r in mine], [r["error"] for r in mine], s=2,
                   alpha=0.25, color=COLOURS.get(law), label=law, rasterized=True)
    ax.axvline(TARGET_TV, color="k", lw=0.8, ls="--")
    ax.axhline(TARGET_ERROR, color="k", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("steady-state torque TV after 2 s [N m/s]")
    ax.set_ylabel("tracking error [%]")
    ax.set_title(f"Spread campaign: {len(rows) // max(len(laws), 1):,} draws per law "
                 "(dashed: the target)")
    leg = ax.legend(markerscale=6, fontsize=8)
    for h in leg.legend_handles:
        h.set_alpha(1.0)
    fig.tight_layout()
    paths.append(out / f"{stem}_error_vs_tv.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(2, len(REFERENCES), figsize=(14, 6.5), sharey="row")
    for j, ref in enumerate(REFERENCES):
        for i, (metric, label, target) in enumerate(
                (("error", "tracking error [%]", TARGET_ERROR),
                 ("tv_steady", "steady TV [N m/s]", TARGET_TV))):
            ax = axes[i, j]
            data = [[r[metric] for r in rows if r["law"] == law and r["reference"] == ref
                     and r[metric] is not None] for law in laws]
            ax.boxplot(data, whis=(5, 95), showfliers=False)
            ax.set_xticks(range(1, len(laws) + 1), [law.replace("sm_pidfc_", "pidfc_")
                                                    for law in laws], rotation=35, fontsize=7)
            ax.axhline(target, color="k", lw=0.8, ls="--")
            ax.set_yscale("log")
            if j == 0:
                ax.set_ylabel(label)
            if i == 0:
                ax.set_title(f"reference: {ref}")
    fig.suptitle("Per law and reference shape: box p25-p75, whiskers p5-p95, dashed: target")
    fig.tight_layout()
    paths.append(out / f"{stem}_by_reference.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def starts_figure(record: dict[str, Any], out: Path) -> Path:
    """Every evaluation of every start: design error against worst design TV, per law."""
    plt = _plt()
    laws = list(record["laws"])
    fig, axes = plt.subplots(1, len(laws), figsize=(3.2 * len(laws), 3.6), sharey=True)
    for ax, law in zip(np.atleast_1d(axes), laws, strict=True):
        trace = record["laws"][law]["trace"]
        for s in sorted({e["start"] for e in trace}):
            mine = [e for e in trace if e["start"] == s]
            ax.scatter([e["worst_tv"] for e in mine], [e["mean_error"] for e in mine], s=6,
                       label=f"start {s}")
        best = record["laws"][law]
        ax.axvline(10.0, color="k", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(law + ("" if best["within_budget"] else " (none within)"), fontsize=9)
        ax.set_xlabel("worst design TV [N m/s]")
    np.atleast_1d(axes)[0].set_ylabel("mean design error [%]")
    np.atleast_1d(axes)[0].legend(fontsize=6)
    fig.suptitle("Fair comparison: every COBYLA evaluation, coloured by start (dashed: budget)")
    fig.tight_layout()
    path = out / "fair_starts.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
