"""``uwarm-hil doctor``: the parsers of /proc text, the lateness figures and the verdict from
fixed inputs; one real (short) measurement as a subprocess, checked for keys, not timing."""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from typing import Any

import numpy as np
import pytest

from uwarm_hil.host import doctor, hostfacts

PROC_STAT = """cpu  100 0 50 800 10 5 5 30 0 0
cpu0 50 0 25 400 5 2 3 15 0 0
cpu1 50 0 25 400 5 3 2 15 0 0
intr 12345
ctxt 999
"""
PROC_STAT_LATER = """cpu  150 0 60 900 10 5 5 70 0 0
cpu0 75 0 30 450 5 2 3 35 0 0
cpu1 75 0 30 450 5 3 2 35 0 0
"""


def test_proc_stat_parses_the_cpu_lines_only() -> None:
    stat = hostfacts.parse_proc_stat(PROC_STAT)
    assert set(stat) == {"cpu", "cpu0", "cpu1"}
    assert stat["cpu"] == [100, 0, 50, 800, 10, 5, 5, 30]


def test_steal_is_the_share_of_each_cpus_ticks_between_two_reads() -> None:
    steal = hostfacts.steal_between(hostfacts.parse_proc_stat(PROC_STAT),
                                    hostfacts.parse_proc_stat(PROC_STAT_LATER), ticks_per_s=100)
    # total: 50 user + 10 system + 100 idle + 40 steal = 200 ticks, 40 of them stolen
    assert steal["percent"] == 20.0
    assert steal["ms"] == 400.0  # 40 ticks at 100 per second
    assert steal["per_cpu_percent"] == {"cpu0": 20.0, "cpu1": 20.0}
    assert steal["irq_ms"] == 0.0


def test_task_stat_with_a_comm_of_spaces_and_parentheses() -> None:
    # 52 fields as in proc(5); flags (field 9) with PF_KTHREAD, utime 7, stime 3,
    # processor 1, rt_priority 80, policy 1 (FIFO)
    fields = ["S", "1"] + ["0"] * 4 + [str(0x00200000)] + ["0"] * 4 + ["7", "3"] \
        + ["0"] * 23 + ["1", "80", "1"] + ["0"] * 11
    text = "4242 (odd (name) x) " + " ".join(fields)
    task = hostfacts.parse_task_stat(text, pid=4240)
    assert task is not None
    assert (task.pid, task.tid, task.comm) == (4240, 4242, "odd (name) x")
    assert task.kernel_thread and task.cpu_ticks == 10
    assert (task.last_cpu, task.rt_priority, task.policy) == (1, 80, 1)
    assert hostfacts.parse_task_stat("garbage", pid=1) is None


def test_realtime_usage_leaves_kernel_threads_out_and_sorts_by_cpu() -> None:
    def task(tid: int, ticks: int, kernel: bool = False) -> hostfacts.TaskStat:
        return hostfacts.TaskStat(pid=tid, tid=tid, comm=f"t{tid}", kernel_thread=kernel,
                                  cpu_ticks=ticks, last_cpu=0, rt_priority=50, policy=1)

    before = [task(1, 0), task(2, 100), task(3, 0, kernel=True)]
    after = [task(1, 50), task(2, 101), task(3, 90, kernel=True)]
    usage = hostfacts.realtime_usage(before, after, seconds=1.0)
    assert [u["tid"] for u in usage] == [1, 2]
    ticks = hostfacts.CLOCK_TICKS
    assert usage[0]["cpu_percent"] == pytest.approx(100.0 * 50 / ticks, abs=0.1)
    assert usage[0]["policy"] == "FIFO"


def test_small_parsers() -> None:
    assert hostfacts.parse_cpu_list("0-2,5\n") == [0, 1, 2, 5]
    assert hostfacts.parse_cpu_list("\n") == []
    assert hostfacts.parse_rt_throttled("cpu#0\n  .rt_throttled : 0\ncpu#1\n"
                                        "  .rt_throttled : 1\n") == 1
    assert hostfacts.parse_rt_throttled("no such lines") is None
    caps = hostfacts.parse_capabilities("Name:\tx\nCapEff:\t0000000000804000\n")
    assert caps >> hostfacts.CAP_SYS_NICE & 1 and caps >> hostfacts.CAP_IPC_LOCK & 1
    assert hostfacts.parse_cpu_stat("nr_periods 3\nnr_throttled 2\n")["nr_throttled"] == 2


def test_lateness_figures_from_a_fixed_series() -> None:
    late_us = np.array([1.0] * 990 + [2.0] * 5 + [1500.0, 4000.0, 25000.0, 12.0, 3.0])
    index = np.arange(late_us.size) * 2  # deadline k of each wake (stalls skip deadlines)
    figures = doctor.lateness_summary((late_us * 1000).astype(np.int64), index)
    assert figures["wakes"] == 1000
    assert figures["p50_us"] == 1.0
    assert figures["p99_us"] == pytest.approx(np.percentile(late_us, 99), abs=0.05)
    assert figures["p99.9_us"] == pytest.approx(np.percentile(late_us, 99.9), abs=0.05)
    assert figures["max_us"] == 25000.0
    assert (figures["over_1ms"], figures["over_3ms"], figures["over_10ms"],
            figures["over_20ms"]) == (3, 2, 1, 1)
    assert figures["longest"] == {"late_us": 25000.0, "at_s": 0.997 * 2}
    assert [s["late_ms"] for s in figures["stalls"]] == [1.5, 4.0, 25.0]  # in time order


def test_the_limits_the_verdict_names_are_the_nodes_defaults() -> None:
    from controller.config import ControllerConfig
    from plant_emulator.node import PlantNodeConfig

    assert ControllerConfig().feedback_timeout_periods == doctor.FEEDBACK_TIMEOUT_PERIODS
    assert PlantNodeConfig().watchdog_ms == doctor.PLANT_WATCHDOG_MS
    assert doctor.controller_realtime() == (ControllerConfig().realtime.priority,
                                            ControllerConfig().realtime.spin_us)


CLEAN: dict[str, Any] = {
    "loop": {"seconds": 5.0, "scheduling": "SCHED_FIFO 80", "priority": 80, "mlockall": "ok",
             "p50_us": 1.0, "p99_us": 30.0, "p99.9_us": 80.0, "max_us": 400.0,
             "over_1ms": 0, "over_3ms": 0, "over_10ms": 0, "over_20ms": 0, "stalls": [],
             "page_faults": {"minor": 0, "major": 0}},
    "during": {"steal": {"percent": 0.0, "ms": 0.0}, "other_realtime": [],
               "throttled": {"rt_throttled": None, "cfs_nr_throttled": 0}},
    "facts": {"cpus": {"count": 2, "isolated": [1], "governor": {"cpu0": "performance"}},
              "kernel": {"preempt_rt": True, "preempt": "PREEMPT_RT"}, "load_average": [0.5],
              "privileges": {}},
}


def figures_with(**changes: Any) -> dict[str, Any]:
    out = copy.deepcopy(CLEAN)
    for path, value in changes.items():
        part, key = path.split("__")
        out[part][key] = value
    return out


def test_a_clean_host_is_real_time_with_no_advice() -> None:
    v = doctor.verdict(CLEAN)
    assert v["level"] == "real-time" and v["advice"] == []
    assert "up to 400 us late" in v["expect"]
    assert "0 such stalls in 5.0 s" in v["faults"]


def test_stalls_over_the_watchdog_fault_a_run_and_are_counted() -> None:
    f = figures_with(loop__over_1ms=6, loop__over_3ms=5, loop__over_20ms=2,
                     loop__max_us=98_400.0)
    v = doctor.verdict(f)
    assert v["level"] == "not real-time"
    assert "up to 98.4 ms late" in v["expect"]
    assert "2 such stalls in 5.0 s" in v["faults"]
    assert "3 more of 3-20 ms" in v["faults"]
    # 2 in 5 s: a 20 s run meets one with 1 - exp(-8) = 100 %
    assert "chance of 100 %" in v["faults"]
    assert v["host_stalls"].startswith("the host's")


def test_a_stall_past_the_feedback_timeout_is_not_real_time() -> None:
    v = doctor.verdict(figures_with(loop__over_1ms=2, loop__over_3ms=1, loop__max_us=4500.0))
    assert v["level"] == "not real-time"
    assert "1 more of 3-20 ms" in v["faults"]


def test_another_realtime_process_is_named_with_its_pid() -> None:
    hog = {"pid": 4242, "tid": 4242, "comm": "spinner", "policy": "FIFO", "priority": 90,
           "last_cpu": 1, "cpu_percent": 85.0}
    f = figures_with(during__other_realtime=[hog], loop__over_1ms=3)
    v = doctor.verdict(f)
    assert v["level"] == "marginal"  # late, but within the feedback timeout
    assert "PID 4242" in v["host_stalls"]
    assert any("PID 4242" in a and "stop it" in a for a in v["advice"])


def test_refused_privileges_and_a_shared_host_give_advice() -> None:
    f = figures_with(loop__scheduling="normal priority (SCHED_FIFO 80 refused: Operation not "
                                      "permitted)", loop__mlockall="refused: ENOMEM",
                     during__steal={"percent": 12.5, "ms": 1250.0})
    f["facts"]["cpus"] |= {"isolated": [], "governor": {"cpu0": "powersave"}}
    f["facts"]["kernel"] = {"preempt_rt": False, "preempt": "PREEMPT_DYNAMIC"}
    f["loop"]["p99.9_us"] = 900.0
    v = doctor.verdict(f)
    text = "\n".join(v["advice"])
    assert v["level"] == "not real-time"  # no SCHED_FIFO: no real-time run at all
    for needle in ("setcap", "memlock", "12.5 %", "isolcpus", "PREEMPT_RT", "performance"):
        assert needle in text, needle


def test_bad_input_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    from uwarm_hil.cli import main

    for argv in (["doctor", "--seconds", "-1"], ["doctor", "--seconds", "nan"],
                 ["doctor", "--json", "/no/such/folder/x.json"], ["doctor", "--cpu", "4000"]):
        with pytest.raises(SystemExit) if argv[1] == "--seconds" else _no_raise():
            assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error" in err, argv


class _no_raise:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> bool:
        return False


def _numbers(value: Any) -> list[float]:
    if isinstance(value, bool):
        return []
    if isinstance(value, int | float):
        return [float(value)]
    if isinstance(value, dict):
        return [x for v in value.values() for x in _numbers(v)]
    if isinstance(value, list):
        return [x for v in value for x in _numbers(v)]
    return []


def test_doctor_measures_and_prints_json() -> None:
    proc = subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "doctor", "--seconds", "0.5",
                           "--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    figures = json.loads(proc.stdout)
    assert set(figures) == {"loop", "during", "facts", "verdict"}
    loop = figures["loop"]
    for key in ("p50_us", "p99_us", "p99.9_us", "max_us", "over_1ms", "over_10ms", "longest",
                "missed_deadlines", "scheduling", "page_faults", "wakes_per_cpu"):
        assert key in loop, key
    assert loop["wakes"] > 0 and loop["max_us"] >= loop["p99_us"] >= loop["p50_us"]
    for key in ("steal", "throttled", "other_realtime", "load_average"):
        assert key in figures["during"], key
    for key in ("kernel", "cpus", "rt_throttling", "privileges", "other_realtime"):
        assert key in figures["facts"], key
    assert figures["verdict"]["level"] in ("real-time", "marginal", "not real-time")
    numbers = _numbers(figures)
    assert numbers and all(math.isfinite(x) for x in numbers)


def test_rt_throttlings_signature_is_named() -> None:
    # measured here: a SCHED_FIFO 50 spinner on the loop's CPU
    stalls = [{"at_s": 0.933, "late_ms": 52.45}, {"at_s": 1.939, "late_ms": 50.24},
              {"at_s": 2.94, "late_ms": 49.25}, {"at_s": 3.94, "late_ms": 49.23}]
    assert doctor.looks_throttled(stalls)
    assert not doctor.looks_throttled(stalls[:1])
    too_close = [{"at_s": 0.5, "late_ms": 50.0}, {"at_s": 0.7, "late_ms": 50.0}]
    assert not doctor.looks_throttled(too_close)
    f = figures_with(loop__over_1ms=4, loop__over_3ms=4, loop__over_20ms=4, loop__stalls=stalls)
    v = doctor.verdict(f)
    assert v["host_stalls"].startswith("RT throttling")
    assert any("sched_rt_runtime_us" in a for a in v["advice"])
