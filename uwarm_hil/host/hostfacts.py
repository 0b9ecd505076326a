"""What this host grants a real-time loop, read from /proc and /sys without running one.

Everything here is cheap (a few ms: one pass over /proc/*/task/*/stat is the dearest) and
has no lasting side effect, so the launcher can call ``host_facts()`` before every run.
The parsers take text and return values, so tests feed them fixed inputs; the readers
return ``None`` or a reason where a file is missing or unreadable, never raise.
"""

from __future__ import annotations

import os
import platform
import resource
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

PROC_STAT_FIELDS = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")
CAP_IPC_LOCK = 14  # mlock beyond RLIMIT_MEMLOCK
CAP_SYS_NICE = 23  # SCHED_FIFO at any priority
PF_KTHREAD = 0x00200000  # /proc/PID/stat flags: a kernel thread
SCHED_POLICY_NAMES = {0: "OTHER", 1: "FIFO", 2: "RR", 3: "BATCH", 5: "IDLE", 6: "DEADLINE"}
REALTIME_POLICIES = (1, 2, 6)
PM_QOS_NO_REQUEST_US = 2_000_000_000  # what /dev/cpu_dma_latency reads when nobody asked
SCHED_DEBUG_PATHS = ("/proc/sched_debug", "/sys/kernel/debug/sched/debug")
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def read_text(path: str | Path) -> str | None:
    try:
        return Path(path).read_text()
    except (OSError, UnicodeDecodeError):
        return None


# ------------------------------------------------------------------ /proc/stat: steal
def parse_proc_stat(text: str) -> dict[str, list[int]]:
    """``cpu``/``cpuN`` lines: the first eight counters (ticks), user .. steal."""
    out: dict[str, list[int]] = {}
    for line in text.splitlines():
        parts = line.split()
        if parts and parts[0].startswith("cpu"):
            values = [int(v) for v in parts[1:1 + len(PROC_STAT_FIELDS)]]
            out[parts[0]] = values + [0] * (len(PROC_STAT_FIELDS) - len(values))
    return out


def steal_between(before: dict[str, list[int]], after: dict[str, list[int]],
                  ticks_per_s: int = CLOCK_TICKS) -> dict[str, Any]:
    """Time the hypervisor ran someone else on our vCPUs (steal), as a share of each CPU's
    ticks, and the guest's own interrupt time (irq + softirq) over the same span."""
    steal_at, irq_at, softirq_at = (PROC_STAT_FIELDS.index(n)
                                    for n in ("steal", "irq", "softirq"))
    per_cpu: dict[str, float] = {}
    out: dict[str, Any] = {"percent": 0.0, "ms": 0.0, "irq_ms": 0.0, "per_cpu_percent": per_cpu}
    for name, now in after.items():
        then = before.get(name)
        if then is None:
            continue
        delta = [a - b for a, b in zip(now, then, strict=True)]
        ticks = sum(delta)
        pct = round(100.0 * delta[steal_at] / ticks, 2) if ticks > 0 else 0.0
        if name == "cpu":
            out["percent"] = pct
            out["ms"] = round(1000.0 * delta[steal_at] / ticks_per_s, 1)
            out["irq_ms"] = round(1000.0 * (delta[irq_at] + delta[softirq_at]) / ticks_per_s, 1)
        else:
            per_cpu[name] = pct
    return out


def proc_stat() -> dict[str, list[int]]:
    return parse_proc_stat(read_text("/proc/stat") or "")


# ------------------------------------------------------------------ threads and policies
@dataclass(frozen=True)
class TaskStat:
    pid: int
    tid: int
    comm: str
    kernel_thread: bool
    cpu_ticks: int  # utime + stime
    last_cpu: int
    rt_priority: int
    policy: int


def parse_task_stat(text: str, pid: int) -> TaskStat | None:
    """One /proc/PID/task/TID/stat line (comm may hold spaces and parentheses)."""
    open_, close = text.find("("), text.rfind(")")
    if open_ < 0 or close < open_:
        return None
    rest = text[close + 2:].split()
    if len(rest) < 39:
        return None
    # rest[i] is field i + 3 of proc(5): flags 9, utime 14, stime 15, processor 39,
    # rt_priority 40, policy 41
    return TaskStat(pid=pid, tid=int(text[:open_]), comm=text[open_ + 1:close],
                    kernel_thread=bool(int(rest[6]) & PF_KTHREAD),
                    cpu_ticks=int(rest[11]) + int(rest[12]), last_cpu=int(rest[36]),
                    rt_priority=int(rest[37]), policy=int(rest[38]))


def realtime_tasks(exclude_pid: int | None = None) -> list[TaskStat]:
    """Every thread with a real-time policy (FIFO, RR, DEADLINE) right now."""
    found = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit() or int(entry.name) == exclude_pid:
            continue
        try:
            tasks = os.listdir(f"/proc/{entry.name}/task")
        except OSError:
            continue  # gone, or not ours to read
        for tid in tasks:
            text = read_text(f"/proc/{entry.name}/task/{tid}/stat")
            task = parse_task_stat(text, int(entry.name)) if text else None
            if task is not None and task.policy in REALTIME_POLICIES:
                found.append(task)
    return found


def describe_task(task: TaskStat, cpu_percent: float | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"pid": task.pid, "tid": task.tid, "comm": task.comm,
                           "policy": SCHED_POLICY_NAMES.get(task.policy, str(task.policy)),
                           "priority": task.rt_priority, "last_cpu": task.last_cpu}
    if cpu_percent is not None:
        out["cpu_percent"] = round(cpu_percent, 1)
    return out


def realtime_usage(before: list[TaskStat], after: list[TaskStat],
                   seconds: float) -> list[dict[str, Any]]:
    """The user-space real-time threads seen after a span, with their CPU share over it
    (a thread that was not real-time before counts from zero: an upper bound)."""
    then = {t.tid: t.cpu_ticks for t in before}
    out = []
    for task in after:
        if task.kernel_thread:
            continue
        used = task.cpu_ticks - then.get(task.tid, task.cpu_ticks)
        out.append(describe_task(task, 100.0 * used / CLOCK_TICKS / seconds
                                 if seconds > 0 else 0.0))
    return sorted(out, key=lambda t: -t["cpu_percent"])


def kernel_realtime_summary(tasks: list[TaskStat]) -> str:
    kernel = [t.rt_priority for t in tasks if t.kernel_thread]
    if not kernel:
        return "none"
    return f"{len(kernel)} at priority {min(kernel)}-{max(kernel)}"


# ------------------------------------------------------------------ RT throttling
def parse_rt_throttled(text: str) -> int | None:
    """Sum of the per-CPU ``.rt_throttled`` flags in sched_debug (None: not in the text)."""
    values = [int(line.split(":")[1]) for line in text.splitlines()
              if line.strip().startswith(".rt_throttled")]
    return sum(values) if values else None


def parse_cpu_stat(text: str) -> dict[str, int]:
    out = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[1].lstrip("-").isdigit():
            out[parts[0]] = int(parts[1])
    return out


def cgroup_cpu_stat_path() -> Path | None:
    """This process's cgroup cpu.stat (v2, or v1's cpu controller)."""
    for line in (read_text("/proc/self/cgroup") or "").splitlines():
        hier, controllers, path = (line.split(":", 2) + ["", ""])[:3]
        if hier == "0" and controllers == "":
            candidate = Path("/sys/fs/cgroup") / path.lstrip("/") / "cpu.stat"
        elif "cpu" in controllers.split(","):
            candidate = Path("/sys/fs/cgroup/cpu") / path.lstrip("/") / "cpu.stat"
        else:
            continue
        if candidate.is_file():
            return candidate
    return None


def throttle_counters() -> dict[str, Any]:
    """Counters to compare before and after a span: sched_debug's rt_throttled (RT
    throttling) and the cgroup's nr_throttled (CFS quota); None where not readable."""
    rt = None
    for path in SCHED_DEBUG_PATHS:
        text = read_text(path)
        if text is not None:
            rt = parse_rt_throttled(text)
            break
    cg_path = cgroup_cpu_stat_path()
    cg = parse_cpu_stat(read_text(cg_path) or "") if cg_path else {}
    return {"rt_throttled": rt, "cfs_nr_throttled": cg.get("nr_throttled")}


def kernel_log_mentions(needle: str) -> int | None:
    """How often the kernel log says ``needle`` since boot (None: /dev/kmsg not readable)."""
    try:
        fd = os.open("/dev/kmsg", os.O_RDONLY | os.O_NONBLOCK)
    except OSError:
        return None
    count = 0
    try:
        while True:
            try:
                record = os.read(fd, 8192)
            except BlockingIOError:
                break
            except OSError:  # EPIPE: a record overwritten while reading; go on
                continue
            if not record:
                break
            count += needle.encode() in record
    finally:
        os.close(fd)
    return count


def rt_throttling_settings() -> dict[str, Any]:
    runtime = read_text("/proc/sys/kernel/sched_rt_runtime_us")
    period = read_text("/proc/sys/kernel/sched_rt_period_us")
    out: dict[str, Any] = {"runtime_us": int(runtime) if runtime else None,
                           "period_us": int(period) if period else None}
    if out["runtime_us"] is not None and out["period_us"]:
        out["share_percent"] = (100.0 if out["runtime_us"] < 0
                                else round(100.0 * out["runtime_us"] / out["period_us"], 1))
    return out


# ------------------------------------------------------------------ kernel and CPUs
def parse_cpu_list(text: str) -> list[int]:
    """``0-2,5`` -> [0, 1, 2, 5]; empty text -> []."""
    cpus: list[int] = []
    for part in text.strip().split(","):
        if not part:
            continue
        lo, _, hi = part.partition("-")
        cpus.extend(range(int(lo), int(hi or lo) + 1))
    return cpus


def kernel_facts() -> dict[str, Any]:
    version = platform.uname().version
    realtime_flag = read_text("/sys/kernel/realtime")
    preempt_mode = read_text("/sys/kernel/debug/sched/preempt")
    return {"release": platform.release(), "version": version,
            "preempt_rt": "PREEMPT_RT" in version or (realtime_flag or "").strip() == "1",
            "preempt": next((w for w in version.split() if w.startswith("PREEMPT")), "none"),
            "preempt_mode": preempt_mode.strip() if preempt_mode else None}


def governors() -> dict[str, str]:
    out = {}
    for gov in sorted(Path("/sys/devices/system/cpu").glob("cpu[0-9]*/cpufreq/scaling_governor")):
        text = read_text(gov)
        if text:
            out[gov.parent.parent.name] = text.strip()
    return out


def cpu_facts() -> dict[str, Any]:
    cmdline = read_text("/proc/cmdline") or ""
    isolated = parse_cpu_list(read_text("/sys/devices/system/cpu/isolated") or "")
    nohz = parse_cpu_list(read_text("/sys/devices/system/cpu/nohz_full") or "")
    return {"count": os.cpu_count() or 1, "allowed": sorted(os.sched_getaffinity(0)),
            "isolated": isolated, "nohz_full": nohz,
            "cmdline": [w for w in cmdline.split()
                        if w.split("=")[0] in ("isolcpus", "nohz_full", "rcu_nocbs",
                                               "irqaffinity", "threadirqs", "idle")],
            "governor": governors(), "idle": idle_facts()}


def idle_facts() -> dict[str, Any]:
    """How idle CPUs wait: the cpuidle driver (``haltpoll`` in a KVM guest hands the vCPU
    back to the hypervisor) and the PM QoS latency request in force (0: idle CPUs poll)."""
    base = Path("/sys/devices/system/cpu/cpuidle")
    request: int | str | None = None
    try:
        fd = os.open("/dev/cpu_dma_latency", os.O_RDONLY)
        try:
            request = int.from_bytes(os.read(fd, 4), "little", signed=True)
            if request >= PM_QOS_NO_REQUEST_US:
                request = "none"
        finally:
            os.close(fd)
    except OSError as exc:
        request = f"unreadable: {exc.strerror}"
    return {"driver": (read_text(base / "current_driver") or "none").strip(),
            "governor": (read_text(base / "current_governor_ro") or
                         read_text(base / "current_governor") or "none").strip(),
            "cpu_dma_latency_us": request}


def load_average() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


# ------------------------------------------------------------------ privileges
def parse_capabilities(status_text: str) -> int:
    for line in status_text.splitlines():
        if line.startswith("CapEff:"):
            return int(line.split()[1], 16)
    return 0


def parse_vm_kb(status_text: str, key: str) -> int | None:
    for line in status_text.splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return None


def limit_text(value: int) -> str | int:
    return "unlimited" if value == resource.RLIM_INFINITY else value


def probe_sched_fifo(priority: int) -> str:
    """Set SCHED_FIFO on a throw-away thread: "ok" or the refusal (nothing else changes)."""
    result = ["not tried"]

    def attempt() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            result[0] = "ok"
        except OSError as exc:
            result[0] = f"refused: {exc.strerror}"

    thread = threading.Thread(target=attempt, name="doctor-fifo-probe")
    thread.start()
    thread.join()
    return result[0]


def privilege_facts(priority: int) -> dict[str, Any]:
    status = read_text("/proc/self/status") or ""
    caps = parse_capabilities(status)
    soft, hard = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    rt_soft, rt_hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    vm_kb = parse_vm_kb(status, "VmSize")
    ipc_lock = bool(caps >> CAP_IPC_LOCK & 1)
    if ipc_lock or soft == resource.RLIM_INFINITY:
        mlock = "expected ok (" + ("CAP_IPC_LOCK" if ipc_lock else "memlock unlimited") + ")"
    elif vm_kb is not None and vm_kb * 1024 > soft:
        mlock = (f"expected to fail: memlock limit {soft // 1024} kB < this process's "
                 f"{vm_kb} kB")
    else:
        mlock = f"expected ok (memlock limit {soft // 1024} kB)"
    return {"uid": os.geteuid(), "cap_sys_nice": bool(caps >> CAP_SYS_NICE & 1),
            "cap_ipc_lock": ipc_lock, "rlimit_rtprio": [limit_text(rt_soft), limit_text(rt_hard)],
            "rlimit_memlock_bytes": [limit_text(soft), limit_text(hard)],
            "mlockall": mlock, "sched_fifo": probe_sched_fifo(priority)}


def host_facts(priority: int = 80) -> dict[str, Any]:
    """The static part: no timing loop.  ``priority``: the SCHED_FIFO priority to probe."""
    rt_now = realtime_tasks(exclude_pid=os.getpid())
    return {"kernel": kernel_facts(), "cpus": cpu_facts(), "load_average": load_average(),
            "rt_throttling": rt_throttling_settings() | {
                "counters": throttle_counters(),
                "kernel_log_throttling_events": kernel_log_mentions("RT throttling activated")},
            "privileges": privilege_facts(priority),
            "steal_since_boot": _steal_since_boot(),
            "other_realtime": [describe_task(t) for t in rt_now if not t.kernel_thread],
            "kernel_realtime_threads": kernel_realtime_summary(rt_now)}


def _steal_since_boot() -> dict[str, Any]:
    zero = {name: [0] * len(PROC_STAT_FIELDS) for name in proc_stat()}
    return steal_between(zero, proc_stat())
