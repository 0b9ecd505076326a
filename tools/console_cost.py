"""What the browser console costs a real-time run: paired runs, with and without --live.

    flock /tmp/uwarm-rt.lock .venv/bin/python tools/console_cost.py --pairs 3 -- --duration 30

Each pair is `uwarm-hil run ARGS` then `uwarm-hil run ARGS --live` (the order alternates,
so a host that gets busier does not favour one side), in fresh folders under --out.  Prints
one Markdown row per run: exit, ok, controller exec p99 and wake-lateness p99 (us), missed
cycles, the hypervisor's steal, and for --live the console's frames, socket drops and CPU
share of one core (its own figures, console.json); writes rows.json.  Measurements, not
asserts: this host is shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any


def one_run(folder: Path, live: bool, run_args: list[str]) -> dict[str, Any]:
    argv = [sys.executable, "-m", "uwarm_hil.cli", "run", *run_args, "--no-report", "--quiet",
            "--out", str(folder), *(["--live"] if live else [])]
    r = subprocess.run(argv, capture_output=True, text=True)
    row: dict[str, Any] = {"live": live, "exit": r.returncode}
    try:
        s = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return {**row, "error": r.stderr.strip().splitlines()[-1:]}
    timing = s.get("controller", {}).get("timing_us", {})
    row.update(ok=s.get("ok"), cause=s.get("cause"),
               exec_p99=timing.get("exec", {}).get("p99"),
               wake_p99=timing.get("wake_lateness", {}).get("p99"),
               missed=s.get("controller", {}).get("overruns_missed_cycles"),
               steal=(s.get("host", {}).get("steal_during_run") or {}).get("percent"),
               log_frames=s.get("bus_log", {}).get("frames_logged"))
    if live:
        try:
            c = json.loads((folder / "console.json").read_text())
            row.update(console_frames=c["frames"], console_drops=c["socket_drops"],
                       console_cpu=c["cpu_s"] / max(c["uptime_s"], 1e-3))
        except (OSError, ValueError, KeyError) as exc:
            row["console_error"] = str(exc)
    return row


def fmt(v: Any) -> str:
    return f"{v:.1f}" if isinstance(v, float) else str(v)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pairs", type=int, default=3)
    p.add_argument("--out", default="runs/console-cost")
    p.add_argument("run_args", nargs=argparse.REMAINDER,
                   help="after --: arguments for `uwarm-hil run`")
    args = p.parse_args()
    run_args = [a for a in args.run_args if a != "--"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    cols = ("live", "exit", "ok", "exec_p99", "wake_p99", "missed", "steal", "log_frames",
            "console_frames", "console_drops", "console_cpu")
    print("| " + " | ".join(cols) + " |\n|" + "---|" * len(cols))
    for i in range(args.pairs):
        for live in ((False, True) if i % 2 == 0 else (True, False)):
            row = one_run(out / f"pair{i:02d}-{'live' if live else 'plain'}", live, run_args)
            rows.append(row)
            print("| " + " | ".join(fmt(row.get(c, "")) for c in cols) + " |", flush=True)
    (out / "rows.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
