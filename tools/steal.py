"""Take a share of every CPU away in bursts, the way a busy hypervisor does (steal).

    .venv/bin/python tools/steal.py --share 0.34 --seconds 60
    .venv/bin/python tools/steal.py --share 0.3 -- .venv/bin/python -m pytest tests/bus -x

One process per CPU, pinned to it, at SCHED_FIFO 99 (above the nodes' 80 and the
recorder's 60): it spins for a burst (exponentially distributed, mean --burst-ms) and then
sleeps long enough that its busy time is --share of the wall time.  That is what CI's host
did to a run (34 % stolen, wakes up to 18 ms late): this reproduces it here on purpose, so
that the real-time guards and the tests can be tried against it.  Without CAP_SYS_NICE the
bursts run at normal priority and only compete (said on stderr).  With a command after `--`,
the stealers run for exactly as long as the command and its exit code is returned.
The kernel's RT throttling (sched_rt_runtime_us) bounds the damage in any case.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import time


def steal_forever(cpu: int, share: float, burst_ms: float, seed: int) -> None:
    os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
    except PermissionError:
        print(f"steal: cpu {cpu}: no SCHED_FIFO (needs CAP_SYS_NICE); bursts only compete",
              file=sys.stderr)
    rng = random.Random(seed)
    while True:
        burst = min(rng.expovariate(1.0 / burst_ms), 20 * burst_ms) * 1e-3
        end = time.perf_counter() + burst
        while time.perf_counter() < end:
            pass
        time.sleep(burst * (1.0 - share) / share)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--share", type=float, default=0.3,
                   help="fraction of each CPU taken, 0 < share < 0.9 (default 0.3)")
    p.add_argument("--burst-ms", type=float, default=3.0,
                   help="mean burst length in ms (default 3; bursts capped at 20x the mean)")
    p.add_argument("--seconds", type=float, default=None,
                   help="stop after this long (without a command; default: until Ctrl-C)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("command", nargs=argparse.REMAINDER,
                   help="-- CMD ...: run CMD while stealing, return its exit code")
    a = p.parse_args(argv)
    if not 0.0 < a.share < 0.9:
        p.error(f"--share must be in (0, 0.9), got {a.share}")
    if a.burst_ms <= 0:
        p.error(f"--burst-ms must be > 0, got {a.burst_ms}")
    cmd = a.command[1:] if a.command[:1] == ["--"] else a.command
    kids = []
    for cpu in sorted(os.sched_getaffinity(0)):
        pid = os.fork()
        if pid == 0:
            try:
                steal_forever(cpu, a.share, a.burst_ms, a.seed * 1000 + cpu)
            finally:
                os._exit(0)
        kids.append(pid)
    print(f"steal: {a.share:.0%} of CPUs {sorted(os.sched_getaffinity(0))} in bursts of "
          f"~{a.burst_ms} ms", file=sys.stderr)
    rc = 0
    try:
        if cmd:
            rc = subprocess.run(cmd).returncode
        elif a.seconds is not None:
            time.sleep(a.seconds)
        else:
            signal.pause()
    except KeyboardInterrupt:
        rc = 130
    finally:
        for pid in kids:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
    return rc


if __name__ == "__main__":
    sys.exit(main())
