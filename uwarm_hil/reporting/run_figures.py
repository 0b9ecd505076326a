"""A run folder's figures from its CSVs: tracking (and kfuzz, s) and timing."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def load_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """A CSV with one header line, as columns' names and a 2-D array."""
    with path.open() as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return header, data


def run_figures(run_dir: Path, law: str, lockstep: bool) -> None:
    """A run folder's tracking and timing figures, from its CSVs (nothing without the plots
    extra: matplotlib); `uwarm-hil report` calls it for a run made with --no-report."""
    try:
        from uwarm_hil.reporting.plots import timing_figure, tracking_figures
    except ImportError:
        return
    trace_path = run_dir / "controller_trace.csv"
    if trace_path.exists():
        header, tr = load_csv(trace_path)
        if tr.size and len(tr) > 10:
            c = {name: i for i, name in enumerate(header)}
            kf = tr[:, [c["kfuzz1"], c["kfuzz2"]]] if not law.startswith("smc") else None
            tracking_figures(run_dir, f"HIL {law}", tr[:, c["t"]], tr[:, [c["q1"], c["q2"]]],
                             tr[:, [c["q1d"], c["q2d"]]], tr[:, [c["tau1"], c["tau2"]]], kf,
                             tr[:, [c["s1"], c["s2"]]])
    timing_path = run_dir / "controller_timing.csv"
    if timing_path.exists():
        header, tm = load_csv(timing_path)
        if tm.size:
            c = {name: i for i, name in enumerate(header)}
            lat = None
            if (run_dir / "plant_trace.csv").exists():
                ph, pt = load_csv(run_dir / "plant_trace.csv")
                lat = pt[:, ph.index("latency_us")] if pt.size else None
            timing_figure(run_dir, tm[:, c["lateness_us"]], tm[:, c["period_us"]], lat,
                          tm[:, c["missed"]], lockstep=lockstep)
