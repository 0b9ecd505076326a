"""Experiment figures: the fuzzy control surface (Fig. 6), law comparisons, Pareto fronts."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from controller.fuzzy import mamdani_centroid  # noqa: E402


def fuzzy_surface_figure(path: Path) -> Path:
    axis = np.linspace(-1, 1, 81)
    s, sd = np.meshgrid(axis, axis, indexing="ij")
    k = mamdani_centroid(s, sd)
    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(s, sd, k, cmap="viridis", linewidth=0, antialiased=True)
    ax.set(xlabel="s / s_scale", ylabel="s' / sdot_scale", zlabel="kfuzz",
           title="kfuzz control surface (Table 2, Mamdani min/max, centroid)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def comparison_figure(path: Path, folder: Path, laws: Sequence[str], plant: str) -> Path:
    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    for law in laws:
        f = folder / law / "trace.npz"
        if not f.exists():
            continue
        tr = np.load(f)["trace"]
        t = tr[:, 0]
        axes[0].plot(t, (tr[:, 5] - tr[:, 1]) * 1e3, lw=0.8, label=law)
        axes[1].plot(t, (tr[:, 6] - tr[:, 2]) * 1e3, lw=0.8, label=law)
        axes[2].plot(t, tr[:, 7], lw=0.5, label=f"{law} tau1")
    axes[0].set(ylabel="e1 [mrad]", title=f"{plant} plant: the three laws")
    axes[1].set(ylabel="e2 [mrad]")
    axes[2].set(ylabel="tau1 [N m]", xlabel="t [s]")
    for ax in axes:
        ax.legend(fontsize=8, loc="upper right")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def pareto_figure(path: Path, points: list[dict[str, Any]], title: str) -> Path:
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for law in sorted({p["law"] for p in points}):
        pts = sorted((p for p in points if p["law"] == law), key=lambda p: p["chattering"])
        x = [p["chattering"] for p in pts]
        y = [p["error"] for p in pts]
        (line,) = ax.plot(x, y, "o-", label=law)
        for p in pts:
            ax.annotate(f"x{p['scale']:g}", (p["chattering"], p["error"]), fontsize=7,
                        textcoords="offset points", xytext=(3, 3))
        default = [p for p in pts if p["scale"] == 1.0]
        if default:
            ax.plot(default[0]["chattering"], default[0]["error"], "*", ms=16,
                    color=line.get_color(), markeredgecolor="k")
    ax.set(xscale="log", yscale="log", xlabel="chattering: torque total variation [N m/s]",
           ylabel="tracking error [%]", title=title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(title="law (star = default gains)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
