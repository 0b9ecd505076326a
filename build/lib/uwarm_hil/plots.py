"""PNG figures of a run: tracking (Fig. 7-9 style), x-y path, errors, torques, kfuzz, timing."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from uwarm_common.arm_model import ArmParams, tip_position  # noqa: E402


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def tracking_figures(out: Path, label: str, t: np.ndarray, q: np.ndarray, qref: np.ndarray,
                     tau: np.ndarray, kfuzz: np.ndarray | None = None,
                     s: np.ndarray | None = None) -> list[Path]:
    """q, qref, tau, kfuzz, s: (n, 2).  Returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    files = []
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5))
    for j in range(2):
        ax = axes[0, j]
        ax.plot(t, qref[:, j], "k--", lw=1.2, label=f"q{j + 1} desired")
        ax.plot(t, q[:, j], lw=1.0, label=f"q{j + 1}")
        ax.set(xlabel="t [s]", ylabel="rad", title=f"{label}: joint {j + 1} tracking")
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[1, j]
        ax.plot(t, (qref[:, j] - q[:, j]) * 1e3, lw=0.8)
        ax.set(xlabel="t [s]", ylabel="mrad", title=f"joint {j + 1} error e = q_d - q")
        ax.grid(alpha=0.3)
    files.append(_save(fig, out / "tracking.png"))

    fig, ax = plt.subplots(figsize=(5.5, 5))
    arm = ArmParams()
    des = np.array([tip_position(a, b, arm) for a, b in qref])
    act = np.array([tip_position(a, b, arm) for a, b in q])
    ax.plot(des[:, 0], des[:, 1], "k--", lw=1.2, label="desired")
    ax.plot(act[:, 0], act[:, 1], lw=1.0, label="actual")
    ax.set(xlabel="x [m]", ylabel="y [m]", title=f"{label}: tip path")
    ax.axis("equal")
    ax.legend(fontsize=8)
    files.append(_save(fig, out / "xy_path.png"))

    rows = 1 + (kfuzz is not None) + (s is not None)
    fig, axes = plt.subplots(rows, 1, figsize=(11, 2.6 * rows), squeeze=False)
    ax = axes[0, 0]
    ax.plot(t, tau[:, 0], lw=0.7, label="tau1")
    ax.plot(t, tau[:, 1], lw=0.7, label="tau2")
    ax.set(xlabel="t [s]", ylabel="N m", title=f"{label}: control input")
    ax.legend(fontsize=8)
    r = 1
    if kfuzz is not None:
        ax = axes[r, 0]
        ax.plot(t, kfuzz[:, 0], lw=0.7, label="kfuzz1")
        ax.plot(t, kfuzz[:, 1], lw=0.7, label="kfuzz2")
        ax.set(xlabel="t [s]", ylabel="kfuzz", title="fuzzy gain", ylim=(0, 1))
        ax.legend(fontsize=8)
        r += 1
    if s is not None:
        ax = axes[r, 0]
        ax.plot(t, s[:, 0], lw=0.7, label="s1")
        ax.plot(t, s[:, 1], lw=0.7, label="s2")
        ax.set(xlabel="t [s]", ylabel="rad/s", title="sliding variables")
        ax.legend(fontsize=8)
    files.append(_save(fig, out / "torque_kfuzz.png"))
    return files


def timing_figure(out: Path, lateness_us: np.ndarray, period_us: np.ndarray,
                  latency_us: np.ndarray | None, missed: np.ndarray) -> Path:
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    bins = np.logspace(0, 5, 151)  # 1 us .. 100 ms, log-spaced
    for ax, data, name in ((axes[0], lateness_us, "wake lateness"),
                           (axes[2], latency_us, "encoder -> torque latency")):
        if data is None or not np.isfinite(data).any():
            ax.set_title(f"{name}: no data")
            continue
        d = data[np.isfinite(data)]
        ax.hist(np.clip(d, bins[0], bins[-1]), bins=bins, log=True)
        ax.set(xscale="log", xlabel="us (values < 1 us in the first bin)", ylabel="cycles",
               title=f"{name}: p99 {np.percentile(d, 99):.0f} us, max {d.max():.0f} us")
    ax = axes[1]
    ax.plot(period_us, lw=0.4)
    idx = np.nonzero(missed > 0)[0]
    if idx.size:
        ax.plot(idx, period_us[idx], "rx", label=f"{int(missed.sum())} missed")
        ax.legend(fontsize=8)
    ax.set(xlabel="cycle", ylabel="us", title="measured period")
    return _save(fig, out / "timing.png")
