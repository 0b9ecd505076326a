"""Long commands show a progress line on a terminal and stay quiet in a log (issue 26)."""

from __future__ import annotations

import os
import pty
import subprocess
import sys

PARETO = [sys.executable, "-m", "uwarm_hil.cli", "pareto", "--duration", "0.05", "--laws",
          "smc", "--scales", "1", "2"]


def _stderr_on_a_terminal(argv: list[str]) -> tuple[int, str]:
    master, slave = pty.openpty()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    seen = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not chunk:
            break
        seen += chunk
    os.close(master)
    return proc.wait(timeout=300), seen.decode(errors="replace")


def test_pareto_shows_its_progress_on_a_terminal(tmp_path) -> None:
    code, seen = _stderr_on_a_terminal([*PARETO, "--out", str(tmp_path)])
    assert code == 0, seen
    assert "\r[" in seen and "2/2 simulations 100 %" in seen


def test_pareto_writes_no_progress_into_a_log(tmp_path) -> None:
    r = subprocess.run([*PARETO, "--out", str(tmp_path)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert "simulations" in r.stderr and "2/2" not in r.stderr  # its own lines, no bar
