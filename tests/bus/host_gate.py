"""Real-time tests on a host that may not keep real time: judge the code, not the weather.

A cross-process real-time test asserts two kinds of things:

- **safety and honesty**, which must hold whatever the host does (the last torque frame is
  zero, nothing moved the arm after a kill, the exit code and ``ok`` agree, a failed run
  names its cause): plain ``assert``, a failure at once;
- **what needs real time** (the run completed ok, a scenario reached its states in time,
  a frame rate): ``needs_realtime(cond, why)``, or a scenario script's exit code
  ``HOST_EXIT`` (75, EX_TEMPFAIL) when the pair faulted on a timing reason it did not
  provoke.

``on_a_realtime_host(attempt, folder)`` runs ``attempt(folder_k)`` up to ``TRIES`` times.
A real-time check that fails is the host's only if the attempt's own measurements say the
host could not keep real time (``HostEvidence``: the hypervisor's steal over the attempt,
the nodes' own missed cycles and not-simulated plant time, another real-time process on
the CPUs); then it is tried again, and after ``TRIES`` such attempts the test is skipped
with those numbers (shown by ``-rs``).  Without that evidence it fails like any assert.
CI's host stole 34 % of the CPU over one run (wakes 18 ms late); ``tools/steal.py``
reproduces that here.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from uwarm_hil.host.hostfacts import proc_stat, realtime_tasks, steal_between

HOST_EXIT = 75  # a scenario's "the host did not let me run", with its evidence on stderr
TRIES = 3
# retries in one test session: once the host has shown it cannot keep real time, further
# tests do not each spend minutes finding it out again (CI stays within its time: at 31 %
# steal the dead-controller test alone took 3 tries of 2 minutes; a whole suite on this
# 2-core machine took 1118 s of the 1064 s CI gives it with 2)
SESSION_RETRIES = 1
_retries_left = [SESSION_RETRIES]
# what counts as "the host could not keep real time" during an attempt
STEAL_PERCENT = 10.0  # quiet here: 1-5 %; CI's failing run: 34 %
MISSED_PERCENT = 5.0  # controller's own missed cycles; ok runs here: 0.3-1.1 %
SIMULATED_FRACTION = 0.95  # the plant emulator's simulated share; ok runs here: 0.98-0.99
# the faults with which a host that cannot keep real time stops a pair
HOST_FAULT_NAMES = frozenset({"FEEDBACK_STALE", "OVERRUN", "TRACKING_LIMIT", "SATURATION_LIMIT",
                              "PLANT_WATCHDOG", "PLANT_LAGGING"})


class RealtimeNotKept(AssertionError):
    """A check that needs the host to keep real time failed."""


def needs_realtime(condition: object, why: str) -> None:
    if not condition:
        raise RealtimeNotKept(why)


@dataclass
class HostEvidence:
    steal_percent: float = 0.0
    missed_percent: float = 0.0  # worst controller of the attempt
    simulated_fraction: float = 1.0  # worst plant of the attempt
    other_realtime: list[str] = field(default_factory=list)

    def host_broke_realtime(self) -> bool:
        return (self.steal_percent >= STEAL_PERCENT or self.missed_percent >= MISSED_PERCENT
                or self.simulated_fraction < SIMULATED_FRACTION or bool(self.other_realtime))

    def __str__(self) -> str:
        text = (f"steal {self.steal_percent:.1f} %, controller missed "
                f"{self.missed_percent:.1f} % of its cycles, plant simulated "
                f"{100 * self.simulated_fraction:.1f} % of its time")
        if self.other_realtime:
            text += f", other real-time threads: {', '.join(self.other_realtime[:4])}"
        return text


def _node_figures(folder: Path, ev: HostEvidence) -> None:
    """The nodes' own figures from every summary the attempt left (killed nodes leave none)."""
    for path in folder.rglob("*summary.json"):
        try:
            s: dict[str, Any] = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        for part in (s, s.get("controller") or {}, s.get("plant") or {}):
            cycles, missed = part.get("cycles"), part.get("overruns_missed_cycles")
            if isinstance(cycles, int) and isinstance(missed, int) and cycles + missed > 0:
                ev.missed_percent = max(ev.missed_percent, 100.0 * missed / (cycles + missed))
            kept = part.get("realtime_kept")
            if isinstance(kept, dict) and isinstance(kept.get("fraction_simulated"), float):
                ev.simulated_fraction = min(ev.simulated_fraction, kept["fraction_simulated"])


def _others(ours: set[int]) -> list[str]:
    return sorted({f"{t.comm}(pid {t.pid}, {t.rt_priority})" for t in realtime_tasks()
                   if not t.kernel_thread and t.pid not in ours})


@contextmanager
def measured(folder: Path) -> Iterator[HostEvidence]:
    """Measure the host over the block; the block's processes leave their summaries (and,
    through TMPDIR, their scenario folders) under ``folder``."""
    ev = HostEvidence()
    before = proc_stat()
    ev.other_realtime = _others({os.getpid()})
    old_tmp = os.environ.get("TMPDIR")
    folder.mkdir(parents=True, exist_ok=True)
    os.environ["TMPDIR"] = str(folder)  # scenarios' mkdtemp land here: their summaries too
    try:
        yield ev
    finally:
        if old_tmp is None:
            os.environ.pop("TMPDIR", None)
        else:
            os.environ["TMPDIR"] = old_tmp
        ev.steal_percent = steal_between(before, proc_stat())["percent"]
        _node_figures(folder, ev)


def on_a_realtime_host(attempt: Callable[[Path], None], folder: Path,
                       tries: int = TRIES) -> None:
    """Run ``attempt`` until it passes; a real-time check the host made fail is retried,
    and after ``tries`` of those the test is skipped, saying what the host did."""
    seen: list[str] = []
    for k in range(1, tries + 1):
        with measured(folder / f"try{k}") as ev:
            try:
                attempt(folder / f"try{k}" / "run")
                return
            except RealtimeNotKept as exc:
                failure = exc
        if not ev.host_broke_realtime():
            raise AssertionError(f"a real-time check failed and the host kept real time "
                                 f"({ev}): {failure}") from failure
        seen.append(f"try {k}: {ev} ({_gist(str(failure))})")
        if _retries_left[0] <= 0:
            break
        if k < tries:
            _retries_left[0] -= 1
    pytest.skip(f"the host could not keep real time in {len(seen)} tries: " + "; ".join(seen))


def _gist(text: str) -> str:
    """The line that says why: a run's NOT OK line, a scenario's "needs real time", else
    the last line (a live status line, a timed-out wait)."""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    for ln in lines:
        if ln.startswith(("NOT OK:", "needs real time:")):
            return ln[:300]
    return lines[-1][:300] if lines else ""


def scenario_result(r: Any) -> None:
    """A scenario script's exit: 0 passes; HOST_EXIT, or a wait for a state of the pair that
    timed out (``scenario_support.pump_until``), is a real-time check; else a failure."""
    if r.returncode == HOST_EXIT or (r.returncode != 0 and "timed out waiting for" in r.stderr):
        raise RealtimeNotKept(r.stdout + r.stderr)
    assert r.returncode == 0, r.stdout + r.stderr
