"""``uwarm-hil doctor``: how late this host wakes a 1 kHz SCHED_FIFO loop, why, and what to
change before a real-time run.

The loop is the nodes' own: absolute CLOCK_MONOTONIC deadlines slept with
``uwarm_common.timing.sleep_until`` and its spin tail, at the controller's SCHED_FIFO
priority, memory locked and the collector frozen, deadlines lost to a stall skipped as the
runner skips them.  Around it: the hypervisor's steal (/proc/stat), RT and CFS throttling,
the other real-time threads and their CPU share, page faults and preemptions of the loop.
``host_facts()`` is the static part (no loop, a few ms); ``host_figures(seconds)`` the
whole measurement, the dict ``--json`` prints.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import itertools
import math
import os
import resource
import threading
from typing import Any

import numpy as np

from uwarm_common.timing import MCL_CURRENT, MCL_FUTURE, _libc, now_ns, sleep_until
from uwarm_hil.host import hostfacts

PERIOD_NS = 1_000_000  # the nodes' 1 kHz
# The nodes' default safety limits (a test checks them against the configs): a node silent
# for longer than these faults a run.
FEEDBACK_TIMEOUT_PERIODS = 3  # controller: feedback older than 3 periods -> FEEDBACK_STALE
PLANT_WATCHDOG_MS = 20.0  # plant: no valid torque for 20 ms -> zero torque
LATE_THRESHOLDS_MS = (1, 3, 10, 20)
MAX_STALLS_LISTED = 20
MAX_SECONDS = 600.0
STEAL_NOTABLE_PERCENT = 1.0
OTHER_RT_NOTABLE_PERCENT = 1.0


def controller_realtime() -> tuple[int, int]:
    """The controller's default SCHED_FIFO priority and spin tail (us), from its config."""
    from controller.config import ControllerConfig

    rt = ControllerConfig().realtime
    return rt.priority, rt.spin_us


host_facts = hostfacts.host_facts
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"


def hold_cpu_dma_latency(us: int) -> tuple[str, int | None]:
    """Ask the idle loop to wake within ``us`` (PM QoS) while the returned fd is open: 0
    keeps idle CPUs polling instead of halting (a VM's vCPU stays with the guest)."""
    try:
        fd = os.open(CPU_DMA_LATENCY, os.O_WRONLY)
    except OSError as exc:
        return f"refused: {exc.strerror}", None
    try:
        os.write(fd, int(us).to_bytes(4, "little", signed=True))
    except OSError as exc:
        os.close(fd)
        return f"refused: {exc.strerror}", None
    return f"ok ({us} us)", fd


# ------------------------------------------------------------------ the loop
def lateness_summary(late_ns: np.ndarray, deadline_index: np.ndarray,
                     period_ns: int = PERIOD_NS) -> dict[str, Any]:
    """Wake lateness in us: percentiles, counts over the thresholds, the stalls (> 1 ms)
    with the time they began (s from the loop's start), the longest first in ``longest``."""
    late_us = np.asarray(late_ns, dtype=float) / 1000.0
    at_s = np.asarray(deadline_index, dtype=float) * period_ns / 1e9
    if late_us.size == 0:
        return {"wakes": 0}
    out: dict[str, Any] = {"wakes": int(late_us.size)}
    for name, q in (("p50", 50.0), ("p99", 99.0), ("p99.9", 99.9)):
        out[f"{name}_us"] = round(float(np.percentile(late_us, q)), 1)
    out["max_us"] = round(float(late_us.max()), 1)
    out["mean_us"] = round(float(late_us.mean()), 2)
    for ms in LATE_THRESHOLDS_MS:
        out[f"over_{ms}ms"] = int(np.sum(late_us > 1000.0 * ms))
    worst = int(np.argmax(late_us))
    out["longest"] = {"late_us": round(float(late_us[worst]), 1), "at_s": round(at_s[worst], 3)}
    stalls = np.nonzero(late_us > 1000.0)[0]
    biggest = stalls[np.argsort(-late_us[stalls], kind="stable")][:MAX_STALLS_LISTED]
    out["stalls"] = [{"at_s": round(float(at_s[i]), 3), "late_ms": round(late_us[i] / 1000, 2)}
                     for i in sorted(biggest)]
    return out


def _thread_switches() -> tuple[int, int]:
    text = hostfacts.read_text(f"/proc/self/task/{threading.get_native_id()}/status") or ""
    vol = hostfacts.parse_vm_kb(text, "voluntary_ctxt_switches") or 0
    invol = hostfacts.parse_vm_kb(text, "nonvoluntary_ctxt_switches") or 0
    return vol, invol


_sched_getcpu = _libc.sched_getcpu
_sched_getcpu.restype = ctypes.c_int


def _snapshot(thread_first: bool) -> dict[str, Any]:
    """The host's counters, taken just before (``thread_first`` False) and just after the
    loop; the thread's own counters closest to it, so the scan's page faults stay out."""
    own = {}
    if thread_first:
        own = {"rusage": resource.getrusage(resource.RUSAGE_THREAD),
               "switches": _thread_switches()}
    snap = {"stat": hostfacts.proc_stat(),
            "rt": hostfacts.realtime_tasks(exclude_pid=os.getpid()),
            "throttle": hostfacts.throttle_counters()}
    if not thread_first:
        own = {"rusage": resource.getrusage(resource.RUSAGE_THREAD),
               "switches": _thread_switches()}
    return snap | own | {"t": now_ns()}


def _loop(seconds: float, priority: int, spin_us: int, cpu: int, lock_memory: bool,
          out: dict[str, Any], idle_poll: bool = False) -> None:
    """The measuring thread: privileges as the nodes take them, the loop, then undo them."""
    out["idle_poll"], qos_fd = hold_cpu_dma_latency(0) if idle_poll else ("not asked", None)
    if cpu >= 0:
        try:
            os.sched_setaffinity(0, {cpu})
            out["cpu"] = cpu
        except OSError as exc:
            out["cpu"] = f"refused: {exc.strerror}"
    locked = False
    if lock_memory:
        locked = _libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0
        out["mlockall"] = "ok" if locked else f"refused: {os.strerror(ctypes.get_errno())}"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        out["scheduling"] = f"SCHED_FIFO {priority}"
    except OSError as exc:
        out["scheduling"] = f"normal priority (SCHED_FIFO {priority} refused: {exc.strerror})"
    gc_was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    n = max(1, int(seconds * 1e9 / PERIOD_NS))
    late = np.zeros(n, dtype=np.int64)
    index = np.zeros(n, dtype=np.int64)
    on_cpu = np.zeros(n, dtype=np.int16)
    spin = spin_us * 1000
    out["before"] = _snapshot(thread_first=False)
    start = out["start_ns"] = now_ns() + PERIOD_NS
    k = i = missed = 0
    while k < n:
        deadline = start + k * PERIOD_NS
        sleep_until(deadline, spin)
        lateness = now_ns() - deadline
        late[i] = lateness
        index[i] = k
        on_cpu[i] = _sched_getcpu()
        i += 1
        if lateness >= PERIOD_NS:  # skip the deadlines a stall took, as the runner does
            lost = lateness // PERIOD_NS
            missed += lost
            k += lost
        k += 1
    out["after"] = _snapshot(thread_first=True)
    with contextlib.suppress(OSError):  # back to normal: nothing to report if refused
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    if gc_was_enabled:
        gc.enable()
    gc.unfreeze()
    if locked:
        _libc.munlockall()
    if qos_fd is not None:
        os.close(qos_fd)
    out["late_ns"], out["index"], out["on_cpu"], out["missed"] = (late[:i], index[:i],
                                                                   on_cpu[:i], missed)


def measure(seconds: float, priority: int | None = None, spin_us: int | None = None,
            cpu: int = -1, lock_memory: bool = True, idle_poll: bool = False) -> dict[str, Any]:
    """Run the loop on its own thread (the caller's scheduling is left alone) and gather the
    host's counters around it."""
    default_priority, default_spin = controller_realtime()
    priority = default_priority if priority is None else priority
    spin_us = default_spin if spin_us is None else spin_us
    result: dict[str, Any] = {"cpu": "any", "mlockall": "not asked"}
    thread = threading.Thread(target=_loop, name="doctor-loop",
                              args=(seconds, priority, spin_us, cpu, lock_memory, result,
                                    idle_poll))
    thread.start()
    thread.join()
    before, after = result["before"], result["after"]
    span = (after["t"] - before["t"]) / 1e9
    ru0, ru1 = before["rusage"], after["rusage"]
    loop = {"seconds": round(span, 3), "period_us": PERIOD_NS // 1000, "priority": priority,
            "spin_us": spin_us, "cpu": result["cpu"], "scheduling": result["scheduling"],
            "mlockall": result["mlockall"], "idle_poll": result["idle_poll"],
            "start_ns": result["start_ns"],
            "missed_deadlines": int(result["missed"]),
            "page_faults": {"minor": ru1.ru_minflt - ru0.ru_minflt,
                            "major": ru1.ru_majflt - ru0.ru_majflt},
            "context_switches": {"voluntary": after["switches"][0] - before["switches"][0],
                                 "involuntary": after["switches"][1] - before["switches"][1]}}
    loop |= lateness_summary(result["late_ns"], result["index"])
    loop |= placement(result["on_cpu"], result["late_ns"])
    during = {"steal": hostfacts.steal_between(before["stat"], after["stat"]),
              "throttled": {k: _delta(before["throttle"][k], after["throttle"][k])
                            for k in before["throttle"]},
              "other_realtime": hostfacts.realtime_usage(before["rt"], after["rt"], span),
              "load_average": hostfacts.load_average()}
    return {"loop": loop, "during": during}


def placement(on_cpu: np.ndarray, late_ns: np.ndarray) -> dict[str, Any]:
    """Which CPUs the loop woke on, how often it moved, and where the longest stall was."""
    if on_cpu.size == 0:
        return {}
    cpus, counts = np.unique(on_cpu, return_counts=True)
    return {"wakes_per_cpu": {f"cpu{c}": int(n) for c, n in zip(cpus, counts, strict=True)},
            "migrations": int(np.sum(on_cpu[1:] != on_cpu[:-1])),
            "longest_on_cpu": int(on_cpu[int(np.argmax(late_ns))])}


def _delta(a: int | None, b: int | None) -> int | None:
    return None if a is None or b is None else b - a


def host_figures(seconds: float = 1.0, priority: int | None = None, spin_us: int | None = None,
                 cpu: int = -1, idle_poll: bool = False,
                 lock_memory: bool = True) -> dict[str, Any]:
    """The loop, the facts and the verdict: what ``uwarm-hil doctor --json`` prints.
    ``lock_memory`` False spares a big caller the mlockall (≈ 0.6 s for the launcher here)."""
    figures = measure(seconds, priority, spin_us, cpu, lock_memory, idle_poll)
    figures["facts"] = host_facts(figures["loop"]["priority"])
    figures["verdict"] = verdict(figures)
    return figures


# ------------------------------------------------------------------ the verdict
def _ms(us: float) -> str:
    return f"{us / 1000:.1f} ms" if us >= 1000 else f"{us:.0f} us"


def verdict(figures: dict[str, Any]) -> dict[str, Any]:
    """Plain words from the figures: what a run can expect, what faults it, what to change."""
    loop, during, facts = figures["loop"], figures["during"], figures["facts"]
    seconds = max(loop["seconds"], 1e-9)
    faulting = loop["over_20ms"]
    one_node = loop["over_3ms"] - faulting
    fifo = loop["scheduling"].startswith("SCHED_FIFO")
    expect = (f"expect wakes up to {_ms(loop['max_us'])} late (p99 {_ms(loop['p99_us'])}, "
              f"p99.9 {_ms(loop['p99.9_us'])}) at {loop['scheduling']}")
    rate = faulting / seconds
    if faulting:
        run_odds = (f"; at that rate a 20 s run meets one with a chance of "
                    f"{100 * (1 - math.exp(-rate * 20)):.0f} %")
    else:
        run_odds = " (a longer --seconds finds rarer ones)"
    faults = (f"with the default limits (feedback timeout {FEEDBACK_TIMEOUT_PERIODS} periods, "
              f"plant watchdog {PLANT_WATCHDOG_MS:g} ms) a stall of > {PLANT_WATCHDOG_MS:g} ms "
              f"faults a run: {faulting} such stalls in {seconds:.1f} s{run_odds}; "
              f"{one_node} more of {FEEDBACK_TIMEOUT_PERIODS}-{PLANT_WATCHDOG_MS:g} ms fault a "
              f"run when they stop one node only")
    advice = _advice(loop, during, facts, fifo)
    if loop["over_3ms"] or not fifo:  # past the feedback timeout: a run at the defaults faults
        level = "not real-time"
    elif loop["over_1ms"]:
        level = "marginal"
    else:
        level = "real-time"
    return {"level": level, "expect": expect, "faults": faults,
            "host_stalls": _stall_owner(loop, during), "advice": advice}


def looks_throttled(stalls: list[dict[str, float]]) -> bool:
    """RT throttling's signature: stalls of about the unused share of the throttling period
    (50 ms of 1 s by default), one a period apart."""
    hits = [s["at_s"] for s in stalls if 40.0 <= s["late_ms"] <= 60.0]
    return len(hits) >= 2 and all(0.9 <= b - a <= 1.1 for a, b in itertools.pairwise(hits))


def _stall_owner(loop: dict[str, Any], during: dict[str, Any]) -> str:
    """Whose the stalls are, as far as the figures tell."""
    if not loop["over_1ms"]:
        return "no stall over 1 ms"
    if looks_throttled(loop["stalls"]):
        return ("RT throttling: stalls of about 50 ms once a second, real-time threads on this "
                "CPU used up sched_rt_runtime_us")
    hogs = [t for t in during["other_realtime"] if t["cpu_percent"] >= OTHER_RT_NOTABLE_PERCENT]
    if hogs:
        return ("other real-time threads ran during the loop: " +
                ", ".join(f"PID {t['pid']} {t['comm']} ({t['policy']} {t['priority']}, "
                          f"{t['cpu_percent']:g} % CPU)" for t in hogs))
    if not loop["scheduling"].startswith("SCHED_FIFO"):
        return "the loop ran at normal priority: any process could delay it"
    if loop["page_faults"]["major"]:
        return f"{loop['page_faults']['major']} major page faults in the loop"
    steal = during["steal"]["percent"]
    return (f"the host's: a SCHED_FIFO {loop['priority']} thread with no other real-time "
            f"thread running was stopped up to {_ms(loop['max_us'])} (steal {steal:g} %): "
            "the hypervisor or the kernel, not this project")


def _advice(loop: dict[str, Any], during: dict[str, Any], facts: dict[str, Any],
            fifo: bool) -> list[str]:
    advice = []
    if not fifo:
        advice.append("SCHED_FIFO was refused: run as root, or `sudo setcap "
                      "cap_sys_nice,cap_ipc_lock+ep $(readlink -f .venv/bin/python)`, or give "
                      "the user an rtprio limit (/etc/security/limits.conf: `USER - rtprio 99`)")
    if not str(loop["mlockall"]).startswith("ok") and loop["mlockall"] != "not asked":
        advice.append(f"mlockall was refused ({loop['mlockall']}): raise the memlock limit "
                      "(`ulimit -l unlimited`, limits.conf `USER - memlock unlimited`) or grant "
                      "CAP_IPC_LOCK")
    for t in during["other_realtime"]:
        if t["cpu_percent"] >= OTHER_RT_NOTABLE_PERCENT:
            advice.append(f"another real-time process holds a CPU: PID {t['pid']} "
                          f"({t['comm']}, {t['policy']} {t['priority']}, {t['cpu_percent']:g} % "
                          f"of a CPU during the loop): stop it, or pin it away from the nodes "
                          f"(`taskset -pc CPU {t['pid']}`)")
    steal = during["steal"]
    if steal["percent"] >= STEAL_NOTABLE_PERCENT:
        advice.append(f"the hypervisor took {steal['percent']:g} % of this VM's CPU time "
                      f"({steal['ms']:g} ms) during the loop: ask for dedicated (pinned, not "
                      "overcommitted) vCPUs; nothing inside the guest fixes steal")
    cpus = facts["cpus"]
    if not cpus["isolated"] and cpus["count"] >= 2:
        advice.append("no isolated CPU: boot with `isolcpus=N nohz_full=N rcu_nocbs=N` and pin "
                      "the nodes there (`[realtime] cpu = N` in each node's config, controller "
                      "and plant on different CPUs)")
    if not facts["kernel"]["preempt_rt"] and loop["p99.9_us"] > 100:
        advice.append(f"the kernel is not PREEMPT_RT ({facts['kernel']['preempt']}): a "
                      "PREEMPT_RT kernel bounds the kernel's own latency")
    bad_gov = {c: g for c, g in cpus["governor"].items() if g != "performance"}
    if bad_gov:
        advice.append(f"CPU frequency governor {sorted(set(bad_gov.values()))}: set "
                      "`performance` (cpupower frequency-set -g performance)")
    thr = during["throttled"]
    if thr.get("rt_throttled") or thr.get("cfs_nr_throttled") or looks_throttled(loop["stalls"]):
        advice.append(f"throttling during the loop (RT {thr.get('rt_throttled')}, CFS quota "
                      f"{thr.get('cfs_nr_throttled')}): a real-time thread ran past "
                      "sched_rt_runtime_us, or the cgroup's CPU quota is too small")
    load = facts["load_average"][0]
    if load > cpus["count"]:
        advice.append(f"load {load:g} on {cpus['count']} CPUs: SCHED_FIFO runs before it, but "
                      "the kernel's own work and a hypervisor's share grow with it")
    if loop["over_20ms"] and not advice:
        advice.append("the stalls come from outside the guest: on this host loosen the limits "
                      "(`--feedback-timeout 50 --watchdog-ms 50`) or run on a real-time host")
    return advice


# ------------------------------------------------------------------ the command
def report_lines(figures: dict[str, Any]) -> list[str]:
    loop, during, facts, v = (figures["loop"], figures["during"], figures["facts"],
                              figures["verdict"])
    kern, cpus, priv, thr = (facts["kernel"], facts["cpus"], facts["privileges"],
                             facts["rt_throttling"])
    steal = during["steal"]
    request = cpus["idle"]["cpu_dma_latency_us"]
    per_cpu = ", ".join(f"{c} {p:g} %" for c, p in steal["per_cpu_percent"].items())
    lines = [
        f"uwarm-hil doctor: {loop['seconds']:g} s at {1e6 / loop['period_us']:g} Hz, "
        f"{loop['scheduling']}, spin tail {loop['spin_us']} us, mlockall {loop['mlockall']}, "
        f"cpu {loop['cpu']}, idle poll {loop['idle_poll']}",
        f"wake lateness: p50 {_ms(loop['p50_us'])}, p99 {_ms(loop['p99_us'])}, p99.9 "
        f"{_ms(loop['p99.9_us'])}, max {_ms(loop['max_us'])} at {loop['longest']['at_s']:g} s "
        f"on cpu{loop['longest_on_cpu']} ({loop['wakes']} wakes, "
        f"{loop['migrations']} CPU changes)",
        "late wakes: " + ", ".join(f"{loop[f'over_{ms}ms']} > {ms} ms"
                                   for ms in LATE_THRESHOLDS_MS)
        + f"; {loop['missed_deadlines']} deadlines missed",
        "stalls > 1 ms (s: ms): " + (", ".join(f"{s['at_s']:g}: {s['late_ms']:g}"
                                                for s in loop["stalls"]) or "none"),
        f"the loop's own: {loop['page_faults']['minor']} minor / {loop['page_faults']['major']} "
        f"major page faults, preempted {loop['context_switches']['involuntary']} times",
        f"steal during the loop: {steal['percent']:g} % ({steal['ms']:g} ms; {per_cpu}); "
        f"guest irq+softirq {steal['irq_ms']:g} ms; "
        f"since boot {facts['steal_since_boot']['percent']:g} %",
        f"load average: {' '.join(f'{x:g}' for x in during['load_average'])} on "
        f"{cpus['count']} CPUs",
        f"RT throttling: {thr['runtime_us']} us per {thr['period_us']} us "
        f"({thr.get('share_percent')} % of each CPU for real-time threads); during the loop: "
        f"RT {_known(during['throttled']['rt_throttled'], 'unknown (no sched_debug)')}, "
        f"CFS quota {_known(during['throttled']['cfs_nr_throttled'], 'unknown')}; kernel log "
        f"'RT throttling activated' since boot: "
        f"{_known(thr['kernel_log_throttling_events'], 'unreadable')}",
        f"kernel: {kern['release']} {kern['preempt']}"
        f"{' (PREEMPT_RT)' if kern['preempt_rt'] else ' (not PREEMPT_RT)'}"
        f"{', preempt mode ' + kern['preempt_mode'] if kern['preempt_mode'] else ''}",
        f"CPUs: allowed {cpus_text(cpus['allowed'])}, isolated {cpus_text(cpus['isolated'])}, "
        f"nohz_full {cpus_text(cpus['nohz_full'])}, governor "
        f"{', '.join(sorted(set(cpus['governor'].values()))) or 'none (no cpufreq)'}"
        + (f", cmdline {' '.join(cpus['cmdline'])}" if cpus["cmdline"] else "")
        + f", idle {cpus['idle']['driver']} (latency request {_us(request)})",
        f"privileges: uid {priv['uid']}, CAP_SYS_NICE {_yes(priv['cap_sys_nice'])}, "
        f"CAP_IPC_LOCK {_yes(priv['cap_ipc_lock'])}, SCHED_FIFO {priv['sched_fifo']}, "
        f"rtprio limit {priv['rlimit_rtprio'][0]}, memlock limit "
        f"{_bytes(priv['rlimit_memlock_bytes'][0])}, mlockall {priv['mlockall']}",
        "other real-time threads during the loop: " + (
            ", ".join(f"PID {t['pid']}/{t['tid']} {t['comm']} {t['policy']} {t['priority']} "
                      f"({t['cpu_percent']:g} % CPU, last on cpu{t['last_cpu']})"
                      for t in during["other_realtime"]) or "none")
        + f" (kernel threads: {facts['kernel_realtime_threads']})",
        f"verdict: {v['level']}: {v['expect']}",
        f"  {v['faults']}",
        f"  stalls: {v['host_stalls']}",
    ]
    if v["advice"]:
        lines.append("advice:")
        lines += [f"  - {a}" for a in v["advice"]]
    return lines


def _us(value: int | str) -> str:
    return f"{value} us" if isinstance(value, int) else value


def _known(value: Any, unknown: str) -> str:
    return unknown if value is None else str(value)


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def cpus_text(cpus: list[int]) -> str:
    return ",".join(map(str, cpus)) or "none"


def _bytes(value: int | str) -> str:
    return value if isinstance(value, str) else f"{value // 1024} kB"


