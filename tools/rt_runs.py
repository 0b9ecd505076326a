"""Real-time runs in a row, with or without CPU hogs, tabulated from their own summaries.

    .venv/bin/python tools/rt_runs.py --runs 10 --hog -- --duration 20
    .venv/bin/python tools/rt_runs.py --runs 3 -- --duration 20 --profile cia402

Each run is `uwarm-hil run ARGS --no-report --quiet` in a fresh folder under --out; with
--hog, one normal-priority busy loop per core runs for the whole run (started before it,
killed after it).  Prints one Markdown row per run (exit, ok, cause, max wake lateness,
missed cycles, tracking error, TV, worst error and longest time at the torque limit while
ACTIVE, stalls, plant lag, exec p50/p90 and its pieces, both nodes' CPU, the steal during
the run and the 1-min load when the lock was taken) and writes rows.json.  --lock FILE
holds that flock around each run, not between runs, so other work can interleave.
Measurements, not asserts: this host is shared and noisy.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HOG = "while True: pass"


@contextlib.contextmanager
def held(lock: str | None) -> Any:
    """The machine's real-time lock (flock) for one run, or nothing."""
    if lock is None:
        yield
        return
    with open(lock, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def one_run(i: int, out: Path, hog: bool, run_args: list[str],
            lock: str | None = None) -> dict[str, Any]:
    with held(lock):
        load = os.getloadavg()[0]
        return {**_one_run(i, out, hog, run_args), "load1": round(load, 2)}


def _one_run(i: int, out: Path, hog: bool, run_args: list[str]) -> dict[str, Any]:
    folder = out / f"run{i:02d}"
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(os.cpu_count() or 1)
            ] if hog else []
    start = time.monotonic()
    try:
        r = subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "run", *run_args,
                            "--no-report", "--quiet", "--out", str(folder)],
                           capture_output=True, text=True)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    return row_of(i, folder, r.returncode, time.monotonic() - start, r.stderr)


def row_of(i: int, folder: Path, returncode: int, wall: float,
           stderr: str = "") -> dict[str, Any]:
    """One run's row, from the summaries in its folder (a run refused before it started has
    none: its last line of stderr is the cause)."""
    try:
        s = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        s = {}
    c = s.get("controller") or {}
    try:  # the controller's own summary: its motion guard's worst error and saturation
        cs = json.loads((folder / "controller_summary.json").read_text())
    except (OSError, ValueError):
        cs = {}
    try:  # the plant's own: whether it kept real time
        ps = json.loads((folder / "plant_summary.json").read_text())
    except (OSError, ValueError):
        ps = {}
    timing = c.get("timing_us") or {}
    tr = s.get("tracking") or {}
    ht = s.get("host_timing") or {}
    steal = ((s.get("host") or {}).get("steal_during_run") or {}).get("percent")
    return {
        "run": i, "exit": returncode, "ok": s.get("ok"), "wall_s": round(wall, 1),
        "cause": s.get("cause") or ("; ".join(s.get("problems", [])) or "") or (
            "" if s else (stderr.strip().splitlines() or [""])[-1]),
        "max_lateness_ms": round((timing.get("wake_lateness") or {}).get("max", float("nan"))
                                 * 1e-3, 2),
        "missed": c.get("overruns_missed_cycles"),
        "tracking_pct": tr.get("percent_tracking_error"),
        "tv_nm_s": tr.get("chattering_tv_nm_per_s"),
        "stalls": ht.get("controller_stalls"),
        "longest_stall_ms": ht.get("controller_longest_stall_ms"),
        "plant_lags": ht.get("plant_lag_events"),
        "resumes": ht.get("controller_resumes_after_gap"),
        "final_state": c.get("final_state"), "fault": c.get("fault"),
        "steal_pct": steal,
        "exec_p50_us": (timing.get("exec") or {}).get("p50"),
        "exec_p90_us": (timing.get("exec") or {}).get("p90"),
        "read_update_write_p50_us": "/".join(
            fmt((timing.get(k) or {}).get("p50")) for k in ("read", "update", "write")),
        "worst_error_mrad": _mrad((cs.get("motion") or {}).get("worst_error_rad")),
        "at_limit_ms": (cs.get("motion") or {}).get("longest_saturation_ms"),
        "active_s": s.get("active_s"),
        "cpu_ctl_plant_pct": "/".join(fmt(x.get("cpu_percent_of_one_core"))
                                      for x in (c, s.get("plant") or {})),
        "plant_simulated": ht.get("plant_fraction_simulated"),
        "plant_late_frames": ((ps.get("realtime_kept") or {}).get("late_frames") or {}
                              ).get("count"),
        "wake_p99_over_bare_p99": ht.get("wake_p99_over_bare_p99"),
    }


def _mrad(rad: float | None) -> float | None:
    return None if rad is None else round(rad * 1e3, 2)


def fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return "" if v is None else str(v)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--hog", action="store_true", help="a busy loop per core during each run")
    p.add_argument("--out", default="runs/rt-runs")
    p.add_argument("--lock", metavar="FILE",
                   help="hold this flock for each run (not between runs): the machine's "
                        "one-real-time-pair rule, e.g. /tmp/uwarm-rt.lock")
    p.add_argument("run_args", nargs=argparse.REMAINDER, help="after --: uwarm-hil run's")
    a = p.parse_args()
    if a.runs < 1:
        p.error("--runs must be >= 1")
    run_args = [x for x in a.run_args if x != "--"]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cols = ["run", "exit", "ok", "cause", "max_lateness_ms", "missed", "tracking_pct",
            "tv_nm_s", "worst_error_mrad", "at_limit_ms", "active_s", "stalls",
            "longest_stall_ms", "plant_lags", "plant_late_frames", "plant_simulated", "resumes",
            "wake_p99_over_bare_p99", "exec_p50_us",
            "exec_p90_us", "read_update_write_p50_us", "cpu_ctl_plant_pct", "steal_pct",
            "load1", "wall_s"]
    print(f"uwarm-hil run {' '.join(run_args)}{'  (hog on each core)' if a.hog else ''}")
    print("| " + " | ".join(cols) + " |\n|" + "---|" * len(cols), flush=True)
    rows = []
    for i in range(a.runs):
        row = one_run(i, out, a.hog, run_args, a.lock)
        rows.append(row)
        print("| " + " | ".join(fmt(row[k]) for k in cols) + " |", flush=True)
    (out / "rows.json").write_text(json.dumps(rows, indent=1))
    ok = sum(1 for r in rows if r["exit"] == 0)
    print(f"{ok} of {len(rows)} exit 0")
    return 0


if __name__ == "__main__":
    sys.exit(main())
