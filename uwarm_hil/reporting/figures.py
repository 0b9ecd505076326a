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
from uwarm_hil.reporting.numfmt import sig3  # noqa: E402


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
    """One row per law: its errors (both joints) and its torques (both joints).  Error axes
    are shared, so the laws compare at a glance; each torque panel keeps its own scale (the
    sign-switching laws chatter across tens of N m) and names its chattering."""
    traces = {law: np.load(folder / law / "trace.npz")["trace"] for law in laws
              if (folder / law / "trace.npz").exists()}
    rows = max(1, len(traces))
    fig, axes = plt.subplots(rows, 2, figsize=(13, 2.8 * rows + 0.6), sharex=True,
                             squeeze=False)
    for r, (law, tr) in enumerate(traces.items()):
        t = tr[:, 0]
        e = (tr[:, 5:7] - tr[:, 1:3]) * 1e3
        tau = tr[:, 7:9]
        ax = axes[r, 0]
        ax.plot(t, e[:, 0], lw=0.8, label="e1")
        ax.plot(t, e[:, 1], lw=0.8, label="e2")
        rms = np.sqrt(np.mean(e**2, axis=0))
        ax.set(ylabel="error [mrad]",
               title=f"{law}: error, RMS {sig3(rms[0])} / {sig3(rms[1])} mrad (joint 1 / 2)")
        if r:
            ax.sharey(axes[0, 0])
        ax = axes[r, 1]
        ax.plot(t, tau[:, 0], lw=0.5, label="tau1")
        ax.plot(t, tau[:, 1], lw=0.5, label="tau2")
        duration = len(tau) * (t[1] - t[0]) if len(t) > 1 else 1.0
        tv = np.abs(np.diff(tau, axis=0)).sum() / duration
        ax.set(ylabel="torque [N m]", title=f"{law}: torque, TV {sig3(tv)} N m/s")
        for ax in axes[r]:
            ax.legend(fontsize=8, loc="upper right")
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set(xlabel="t [s]")
    fig.suptitle(f"{plant} plant: each law in its own row (errors left, torques right)")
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
