"""PNG figures of a run: tracking (Fig. 7-9 style), x-y path and tip error, torques, kfuzz,
timing."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from uwarm_common.arm_model import ArmParams, tip_position  # noqa: E402
from uwarm_hil.reporting.numfmt import sig3  # noqa: E402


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

    files.append(xy_figure(out / "xy_path.png", label, t, q, qref))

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


def xy_figure(path: Path, label: str, t: np.ndarray, q: np.ndarray,
              qref: np.ndarray) -> Path:
    """The tip path (desired and actual overlap at this scale) and, beside it, the tip's
    error alone: desired minus actual position in mm, coloured by time."""
    arm = ArmParams()
    des = np.array([tip_position(a, b, arm) for a, b in qref])
    act = np.array([tip_position(a, b, arm) for a, b in q])
    err = (des - act) * 1e3
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    ax = axes[0]
    ax.plot(des[:, 0], des[:, 1], "k--", lw=1.2, label="desired")
    ax.plot(act[:, 0], act[:, 1], lw=1.0, label="actual")
    ax.set(xlabel="x [m]", ylabel="y [m]", title=f"{label}: tip path (the two overlap)")
    ax.axis("equal")
    ax.legend(fontsize=8)
    ax = axes[1]
    points = ax.scatter(err[:, 0], err[:, 1], c=t, s=1.5, cmap="viridis")
    ax.plot(0, 0, "k+", ms=12)
    radius = np.hypot(err[:, 0], err[:, 1])
    ax.set(xlabel="x error [mm]", ylabel="y error [mm]",
           title=f"tip error, desired - actual: RMS {sig3(np.sqrt(np.mean(radius**2)))} mm, "
                 f"max {sig3(radius.max())} mm")
    ax.axis("equal")
    ax.grid(alpha=0.3)
    fig.colorbar(points, ax=ax, label="t [s]")
    return _save(fig, path)


LOCKSTEP_NOTE = ("lockstep: the plant waits for every torque frame, so these are the "
                 "exchange times of a loop that is not real time (no deadlines; lateness is 0 "
                 "by construction)")


def timing_figure(out: Path, lateness_us: np.ndarray, period_us: np.ndarray,
                  latency_us: np.ndarray | None, missed: np.ndarray,
                  lockstep: bool = False) -> Path:
    """Wake lateness, measured period and encoder -> torque latency of the controller.  In
    lockstep none of these is a real-time measurement: the titles say what they are."""
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.4 if lockstep else 4))
    bins = np.logspace(0, 5, 151)  # 1 us .. 100 ms, log-spaced
    names = ("wake lateness", "encoder -> torque latency")
    if lockstep:
        names = ("wake lateness (0: no deadlines)", "feedback sent -> torque received")
    for ax, data, name in ((axes[0], lateness_us, names[0]), (axes[2], latency_us, names[1])):
        if lockstep and ax is axes[0]:
            ax.text(0.5, 0.5, "lockstep has no deadlines:\nno wake lateness to measure",
                    ha="center", va="center", transform=ax.transAxes)
            ax.set(title="wake lateness", xticks=[], yticks=[])
            continue
        if data is None or not np.isfinite(data).any():
            ax.set_title(f"{name}: no data")
            continue
        d = data[np.isfinite(data)]
        ax.hist(np.clip(d, bins[0], bins[-1]), bins=bins, log=True)
        ax.set(xscale="log", xlabel="µs (values < 1 µs in the first bin)", ylabel="cycles",
               title=f"{name}:\np99 {sig3(np.percentile(d, 99))} µs, max {sig3(d.max())} µs")
    ax = axes[1]
    ax.plot(period_us, lw=0.4)
    idx = np.nonzero(missed > 0)[0]
    if idx.size:
        ax.plot(idx, period_us[idx], "rx", label=f"{int(missed.sum())} missed")
        ax.legend(fontsize=8)
    ax.set(xlabel="cycle", ylabel="µs",
           title="time between exchanges (not a period)" if lockstep else "measured period")
    if lockstep:
        fig.suptitle(LOCKSTEP_NOTE, fontsize=9)
    return _save(fig, out / "timing.png")
