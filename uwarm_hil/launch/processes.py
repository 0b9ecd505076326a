"""The nodes as child processes: started to die with the launcher, stopped within a bound."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from uwarm_common.netns import die_with_parent

STOP_TIMEOUT_S = 10.0  # per node, after SIGTERM, before SIGKILL


def start(module: str, argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    """A node that dies with the launcher (PDEATHSIG) and ignores the terminal's Ctrl-C
    (own process group): the launcher stops it, in order."""
    with log.open("w") as out:
        return subprocess.Popen([sys.executable, "-m", module, *argv], stdout=out,
                                stderr=subprocess.STDOUT, preexec_fn=die_with_parent)


def terminate(proc: subprocess.Popen[Any], timeout: float) -> bool:
    """SIGTERM (unless it has ended), then up to ``timeout`` s for it to exit, SIGKILL after
    that; always reaped.  True when it stopped by itself."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
        proc.wait()
        return False
    return True


def stop_process(proc: subprocess.Popen[bytes], problems: list[str], name: str) -> None:
    if not terminate(proc, STOP_TIMEOUT_S):
        problems.append(f"{name} did not stop within {STOP_TIMEOUT_S:g} s of SIGTERM: killed")


def wait_until(predicate: Any, timeout: float, *, step: float = 0.01) -> bool:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() >= end:
            return False
        time.sleep(step)
    return True
