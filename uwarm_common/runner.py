"""One runner for both roles: read -> update -> write -> record -> sleep until the deadline.

Real time: deadlines are absolute (start + k period + the task's phase shift); a cycle whose
work ends after the next deadline skips the deadlines already lost (counted as missed, never
made up in a burst), and a task that integrates physics is told how many periods it skipped.
Lockstep: the task's ``poll`` waits for the frame that makes a cycle due, then the same read
-> update -> write -> record.  Clock and sleep are injected, so tests run the runner on a
fake clock.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from uwarm_common.timing import CpuMeter, now_ns, realtime_privileges, sleep_until


class CycleTimes:
    """The timestamps of one cycle (CLOCK_MONOTONIC ns); one instance, reused."""

    __slots__ = ("index", "deadline", "wake", "read_done", "update_done", "write_done",
                 "missed")

    def __init__(self) -> None:
        self.index = 0
        self.deadline = self.wake = self.read_done = self.update_done = self.write_done = 0
        self.missed = 0  # deadlines skipped because this cycle overran


class CyclicTask(Protocol):
    phase_ns: int  # shift of the deadlines (phase lock); 0 for a free-running task

    def read(self, now: int) -> None: ...
    def update(self, now: int) -> None: ...
    def write(self, now: int) -> None: ...
    def record(self, times: CycleTimes) -> None: ...
    def after(self, now: int) -> None: ...  # off the critical path, before the sleep
    def skipped(self, periods: int) -> None: ...  # deadlines lost (physics catches up)
    def finished(self) -> bool: ...


class LockstepTask(Protocol):
    def begin(self) -> None: ...
    def poll(self, timeout: float) -> bool: ...  # True when a cycle is due (frame in hand)
    def update(self, now: int) -> None: ...
    def write(self, now: int) -> None: ...
    def record(self, times: CycleTimes) -> None: ...
    def finished(self) -> bool: ...


class Runner:
    def __init__(self, period_ns: int, *, clock: Callable[[], int] = now_ns,
                 sleep: Callable[[int, int], None] = sleep_until, spin_ns: int = 0,
                 spin_every: int = 1, rehearse: Callable[[], None] | None = None,
                 rehearsal_ns: int = 0) -> None:
        if period_ns <= 0:
            raise ValueError("period must be > 0")
        self.period_ns = period_ns
        self.clock = clock
        self.sleep = sleep
        self.spin_ns = spin_ns  # busy-wait this long before the deadline (wake on time)
        self.spin_every = spin_every  # ... on every n-th deadline only (the plant's tick)
        self.rehearse = rehearse  # warms the caches just before the spin tail
        self.rehearsal_ns = rehearsal_ns
        self.running = True
        self.cycles = 0  # cycles executed
        self.missed = 0  # deadlines skipped
        self.times = CycleTimes()

    def stop(self, *_: object) -> None:
        self.running = False

    def run_realtime(self, task: CyclicTask) -> None:
        period, clock, sleep, c = self.period_ns, self.clock, self.sleep, self.times
        start = clock() + period
        k = 0
        while self.running and not task.finished():
            deadline = start + k * period + task.phase_ns
            late = clock() - deadline
            if late >= period:  # the previous cycle's tail ran past whole periods
                lost = late // period
                self.missed += lost
                task.skipped(lost)
                k += lost
                deadline += lost * period
            spin = self.spin_ns if k % self.spin_every == 0 else 0
            if spin and self.rehearse is not None:
                sleep(deadline - spin - self.rehearsal_ns, 0)
                self.rehearse()
            sleep(deadline, spin)
            c.index, c.deadline = k, deadline
            c.wake = clock()
            task.read(c.wake)
            c.read_done = clock()
            task.update(c.read_done)
            c.update_done = clock()
            task.write(c.update_done)
            c.write_done = end = clock()
            next_deadline = deadline + period
            c.missed = (end - next_deadline) // period + 1 if end > next_deadline else 0
            if c.missed:
                self.missed += c.missed
                task.skipped(c.missed)
            task.record(c)
            task.after(end)
            k += 1 + c.missed
            self.cycles += 1

    def run_lockstep(self, task: LockstepTask, timeout: float = 0.05) -> None:
        task.begin()
        while self.lockstep_poll(task, timeout):
            pass

    def lockstep_poll(self, task: LockstepTask, timeout: float) -> bool:
        """At most one cycle; False once the run is over (an in-process driver interleaves
        two tasks with timeout 0)."""
        if not self.running or task.finished():
            return False
        c, clock = self.times, self.clock
        if not task.poll(timeout):
            return True
        c.index = self.cycles
        c.deadline = c.wake = c.read_done = clock()
        task.update(c.read_done)
        c.update_done = clock()
        task.write(c.update_done)
        c.write_done = clock()
        c.missed = 0
        task.record(c)
        self.cycles += 1
        return True


class RunnerNode:
    """Both nodes' life around their runner: the process's real-time privileges and CPU
    meter, the set-up, real time or lockstep, and what goes out at the end (in ``finally``).
    A node says what is its own: ``prepare`` (before the cycles; False: the set-up failed,
    the run ends there), ``start_realtime``, ``lockstep_task`` and ``finish``."""

    cfg: Any  # a node config: ``realtime``, ``lockstep``
    runner: Runner
    cpu: CpuMeter
    stop_reason: str
    realtime_report: dict[str, str]
    lockstep_timeout = 0.05  # one poll's wait for the peer's frame [s]

    def stop(self, *_: object) -> None:
        self.stop_reason = self.stop_reason or "stopped by signal"
        self.runner.stop()

    def run(self) -> None:
        with realtime_privileges(self.cfg.realtime) as self.realtime_report:
            self.cpu.start()
            if not self.prepare():
                return
            try:
                if self.cfg.lockstep:
                    self.runner.run_lockstep(self.lockstep_task(), self.lockstep_timeout)
                else:
                    self.start_realtime()
                    self.runner.run_realtime(self.realtime_task())
            finally:
                self.finish()

    def prepare(self) -> bool:
        return True

    def start_realtime(self) -> None:
        """Right before the first real-time cycle."""

    def realtime_task(self) -> CyclicTask:
        return self  # type: ignore[return-value]  # a node is its own cyclic task

    def lockstep_task(self) -> LockstepTask:
        return self  # type: ignore[return-value]

    def finish(self) -> None:
        """After the last cycle (also after an exception in one)."""
