"""Measure the run recorder's loss: N runs of ``uwarm-hil run``, one table row each.

    python tools/logger_loss.py --runs 10 --duration 20             # real time
    python tools/logger_loss.py --runs 10 --duration 10 --lockstep --load

``--load`` keeps a busy-loop process running on the side (another core's worth of load).
Each row compares what the controller says it sent with what bus.log holds, and the
recorder's own account (kernel socket drops, receive/write errors).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path


def one_run(out: Path, duration: float, lockstep: bool) -> dict:
    argv = [sys.executable, "-m", "uwarm_hil.cli", "run", "--duration", str(duration),
            "--out", str(out), "--quiet"] + (["--lockstep"] if lockstep else [])
    rc = subprocess.run(argv, capture_output=True, text=True).returncode
    s = json.loads((out / "summary.json").read_text())
    return {"rc": rc, "ok": s["ok"], "problems": s["problems"],
            "torque_sent": s.get("controller", {}).get("frames", {}).get("torque_sent"),
            "torque_logged": s["frames_on_bus"].get("TORQUE_COMMAND", 0),
            "frames_logged": s["bus_log"]["frames_logged"], "lost": s["bus_log"]["lost"],
            "socket_drops": s["bus_log"]["socket_drops"]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--lockstep", action="store_true")
    p.add_argument("--load", action="store_true", help="a busy-loop process alongside")
    a = p.parse_args()
    load = subprocess.Popen([sys.executable, "-c", "while 1: pass"]) if a.load else None
    rows = []
    try:
        with tempfile.TemporaryDirectory() as d:
            for i in range(a.runs):
                rows.append(one_run(Path(d) / f"run{i}", a.duration, a.lockstep))
                print(json.dumps(rows[-1]), file=sys.stderr)
    finally:
        if load:
            load.kill()
    print("| run | exit | ok | torque sent | torque logged | frames logged | lost | "
          "socket drops |\n|---|---|---|---|---|---|---|---|")
    for i, r in enumerate(rows):
        print(f"| {i + 1} | {r['rc']} | {r['ok']} | {r['torque_sent']} | {r['torque_logged']} | "
              f"{r['frames_logged']} | {r['lost']} | {r['socket_drops']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
