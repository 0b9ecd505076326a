"""A real-time pair under a random-frame storm from a third process (run in isolation)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PY = sys.executable
BUS = ["-i", "udp_multicast"]


def main() -> None:
    d = Path(tempfile.mkdtemp())
    c = subprocess.Popen([PY, "-m", "controller.cli", *BUS, "--enable-on-start",
                          "--feedback-timeout", "20", "--run-dir", str(d)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    p = subprocess.Popen([PY, "-m", "plant_emulator.cli", *BUS, "--run-dir", str(d)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(2.0)
    inj = subprocess.run([PY, "-m", "uwarm_hil.cli", "inject", "random", *BUS, "--rate",
                          "5000", "--count", "100000"], capture_output=True, text=True)
    time.sleep(0.5)
    for proc in (c, p):
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    print(json.dumps({"injector": json.loads(inj.stdout), "dir": str(d),
                      "controller": json.loads((d / "controller_summary.json").read_text()),
                      "plant": json.loads((d / "plant_summary.json").read_text())}))


if __name__ == "__main__":
    main()
