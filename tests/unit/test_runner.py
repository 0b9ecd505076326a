"""The shared runner on a fake clock: absolute deadlines, missed cycles skipped and counted."""

from __future__ import annotations

from uwarm_common.runner import CycleTimes, Runner

PERIOD = 1_000_000  # 1 ms


class FakeClock:
    """Time moves only when the runner sleeps or a task says it worked."""

    def __init__(self) -> None:
        self.t = 0

    def __call__(self) -> int:
        return self.t

    def sleep(self, deadline: int, spin: int) -> None:
        self.t = max(self.t, deadline)


class Task:
    def __init__(self, clock: FakeClock, work: dict[int, int], cycles: int) -> None:
        self.clock, self.work, self.cycles = clock, work, cycles
        self.phase_ns = 0
        self.calls: list[str] = []
        self.rows: list[tuple[int, int, int]] = []  # (index, lateness, missed)
        self.skips: list[int] = []
        self.done = 0

    def read(self, now: int) -> None:
        self.calls.append("read")

    def update(self, now: int) -> None:
        self.calls.append("update")
        self.clock.t += self.work.get(self.done, 10_000)  # the law's cost this cycle

    def write(self, now: int) -> None:
        self.calls.append("write")

    def record(self, c: CycleTimes) -> None:
        self.calls.append("record")
        self.rows.append((c.index, c.wake - c.deadline, c.missed))

    def after(self, now: int) -> None:
        self.calls.append("after")
        self.done += 1

    def skipped(self, periods: int) -> None:
        self.skips.append(periods)

    def finished(self) -> bool:
        return self.done >= self.cycles


def _run(work: dict[int, int], cycles: int = 6) -> tuple[Runner, Task]:
    clock = FakeClock()
    task = Task(clock, work, cycles)
    runner = Runner(PERIOD, clock=clock, sleep=clock.sleep)
    runner.run_realtime(task)
    return runner, task


def test_each_cycle_is_read_update_write_record_after_on_absolute_deadlines() -> None:
    runner, task = _run({})
    assert task.calls[:5] == ["read", "update", "write", "record", "after"]
    assert [r[0] for r in task.rows] == [0, 1, 2, 3, 4, 5]
    assert all(r[1] == 0 for r in task.rows)  # woke exactly at each deadline
    assert runner.cycles == 6 and runner.missed == 0


def test_an_overrun_skips_the_lost_deadlines_and_counts_them() -> None:
    # cycle 2 works 3.5 periods: deadlines 3, 4 and 5 are lost; the next cycle is 6
    runner, task = _run({2: 3_500_000})
    assert [r[0] for r in task.rows] == [0, 1, 2, 6, 7, 8]
    assert task.rows[2][2] == 3 and runner.missed == 3
    assert task.skips == [3]  # the task is told (a plant integrates them)
    assert task.rows[3][1] == 0  # and is back on its grid, not late


def test_a_stall_before_the_deadline_is_lateness_not_a_burst() -> None:
    clock = FakeClock()
    task = Task(clock, {}, 4)
    stalled = {"done": False}

    def stalling_sleep(deadline: int, spin: int) -> None:
        clock.sleep(deadline, spin)
        if task.done == 1 and not stalled["done"]:
            stalled["done"] = True
            clock.t += 2_500_000  # the VM stops us 2.5 ms past the deadline

    runner = Runner(PERIOD, clock=clock, sleep=stalling_sleep)
    runner.run_realtime(task)
    # cycle 1 wakes 2.5 ms late; it ends after deadline 3, so deadlines 2 and 3 are skipped
    assert task.rows[1] == (1, 2_500_000, 2)
    assert [r[0] for r in task.rows] == [0, 1, 4, 5] and runner.missed == 2


def test_phase_shift_moves_the_deadlines() -> None:
    clock = FakeClock()
    task = Task(clock, {}, 3)
    task.phase_ns = 300_000
    Runner(PERIOD, clock=clock, sleep=clock.sleep).run_realtime(task)
    assert all(r[1] == 0 for r in task.rows)
    assert clock.t % PERIOD == 300_000 + 10_000  # woke at k ms + 0.3 ms, then 10 us of work


def test_stop_ends_the_loop_after_the_current_cycle() -> None:
    clock = FakeClock()
    task = Task(clock, {}, 100)
    runner = Runner(PERIOD, clock=clock, sleep=clock.sleep)
    task.after = lambda now: (runner.stop(), setattr(task, "done", task.done + 1))  # type: ignore[method-assign]
    runner.run_realtime(task)
    assert runner.cycles == 1


def test_rehearsal_runs_before_the_spin_tail() -> None:
    clock = FakeClock()
    task = Task(clock, {}, 2)
    sleeps: list[int] = []

    def sleep(deadline: int, spin: int) -> None:
        sleeps.append(deadline - spin)
        clock.sleep(deadline, spin)

    rehearsed: list[int] = []
    Runner(PERIOD, clock=clock, sleep=sleep, spin_ns=100_000,
           rehearse=lambda: rehearsed.append(clock.t), rehearsal_ns=80_000).run_realtime(task)
    start = PERIOD
    assert rehearsed[0] == start - 180_000  # woke 180 us early, rehearsed, then spun


class StepTask:
    """Lockstep: a cycle is due when poll says a frame arrived."""

    def __init__(self, due: list[bool]) -> None:
        self.due = due
        self.cycles: list[int] = []
        self.began = False

    def begin(self) -> None:
        self.began = True

    def poll(self, timeout: float) -> bool:
        return self.due.pop(0)

    def update(self, now: int) -> None:
        pass

    def write(self, now: int) -> None:
        pass

    def record(self, c: CycleTimes) -> None:
        self.cycles.append(c.index)

    def finished(self) -> bool:
        return not self.due


def test_lockstep_runs_a_cycle_per_due_poll() -> None:
    clock = FakeClock()
    task = StepTask([True, False, False, True, True])
    runner = Runner(PERIOD, clock=clock, sleep=clock.sleep)
    runner.run_lockstep(task)
    assert task.began and task.cycles == [0, 1, 2] and runner.cycles == 3
