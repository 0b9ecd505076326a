"""PID 1 of the isolated namespace: set up loopback multicast, run one command, pass signals
on, and leave nothing behind.

``unshare --pid --fork --kill-child`` makes this process the namespace's init.  It forwards
SIGINT/SIGTERM/SIGHUP to the command, reaps every orphan, and when the command ends asks
what is left to stop (SIGTERM, so a node still sends its zero-torque frames) before exiting;
the kernel then kills anything remaining, because the namespace's init is gone.
Exit status: the command's (128 + signal number when a signal ended it).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time

FORWARDED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
GRACE_S = 5.0


def _status(wait_status: int) -> int:
    if os.WIFSIGNALED(wait_status):
        return 128 + os.WTERMSIG(wait_status)
    return os.WEXITSTATUS(wait_status)


def _reap_all(deadline: float) -> bool:
    """Reap children until none is left or the deadline passes; True when none is left."""
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return True
        if pid == 0:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.02)


def main(argv: list[str]) -> int:
    from uwarm_common.netns import ENV_MARK, prepare_loopback

    if not argv:
        argv = ["sh"]
    prepare_loopback()
    os.environ[ENV_MARK] = "1"
    try:
        child = subprocess.Popen(argv)
    except OSError as exc:
        print(f"error: cannot run {argv[0]}: {exc.strerror or exc}", file=sys.stderr)
        return 127

    def forward(signum: int, _frame: object) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(child.pid, signum)

    for sig in FORWARDED:
        signal.signal(sig, forward)
    code = 0
    while True:  # reap orphans as they come, until the command itself ends
        pid, wait_status = os.waitpid(-1, 0)
        if pid == child.pid:
            code = _status(wait_status)
            break
    for sig in FORWARDED:
        signal.signal(sig, signal.SIG_IGN)
    try:
        os.kill(-1, signal.SIGTERM)  # from a namespace's init: every process in it but us
    except ProcessLookupError:
        return code
    _reap_all(time.monotonic() + GRACE_S)
    return code  # exiting kills whatever ignored SIGTERM


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
