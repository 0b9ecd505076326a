#!/usr/bin/env python3
"""Benchmarks as ratios against a reference measured in the same run (not pass/fail tests).

    .venv/bin/python tools/bench.py [--quick]     # prints markdown, writes BENCHMARKS.md
    .venv/bin/python tools/bench.py --only batch  # just the batch simulator rows, merged in

Median of repeats; the machine is shared and noisy, so read ratios, not absolute numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from controller.config import ControllerConfig  # noqa: E402
from controller.fuzzy import build_skfuzzy_system  # noqa: E402
from plant_emulator.physics.dynamics import PlantParams, arm_rhs  # noqa: E402
from plant_emulator.physics.integrator import RK4  # noqa: E402
from uwarm_common.codec import Receiver, Transmitter, load_codec  # noqa: E402
from uwarm_common.netns import isolated_command  # noqa: E402
from uwarm_hil.simulation.closed_loop import build_core  # noqa: E402


def per_call_us(fn: Callable[[], object], n: int, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        times.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(times)


def bench_law() -> tuple[float, float]:
    core = build_core(ControllerConfig(), 1 << 20)
    k = [0]

    def step() -> None:
        k[0] += 1
        core.from_counts(k[0] * 1e-3, 1000 + k[0], 2000 - k[0])

    ours = per_call_us(step, 20000)
    sim = build_skfuzzy_system(1001)

    def skfuzzy_step() -> None:  # the same law with scikit-fuzzy computing kfuzz twice
        step()
        for s in (0.1, -0.2):
            sim.input["s"] = s
            sim.input["sdot"] = 0.3
            sim.compute()

    ref = per_call_us(skfuzzy_step, 20, 3)
    return ours, ref


def bench_codec() -> tuple[float, float]:
    import cantools

    codec = load_codec()
    tq, enc = codec["TORQUE_COMMAND"], codec["ENCODER_FEEDBACK"]
    ttx, etx = Transmitter(tq), Transmitter(enc)
    trx, erx = Receiver(tq, None), Receiver(enc, None)
    ttx.values[:] = [0, 3, 12.5, -4.25, 1]
    etx.values[:] = [0, 0, 0, 1, 123456, -65432]

    def ours() -> None:
        trx.accept(ttx.pack())
        erx.accept(etx.pack())

    db = cantools.database.load_file(str(ROOT / "dbc" / "uwarm.dbc"), strict=True)
    mt, me = db.get_message_by_name("TORQUE_COMMAND"), db.get_message_by_name("ENCODER_FEEDBACK")
    vt = {"TorqueCmd_CRC": 0, "TorqueCmd_Counter": 1, "TorqueCmd_EchoCounter": 3,
          "TorqueCmd_Joint1": 12.5, "TorqueCmd_Joint2": -4.25, "TorqueCmd_Enable": 1}
    ve = {"Encoder_CRC": 0, "Encoder_Counter": 1, "Encoder_WatchdogTripped": 0,
          "Encoder_PlantFault": 0, "Encoder_Lockstep": 1, "Encoder_Joint1": 123456,
          "Encoder_Joint2": -65432}

    def theirs() -> None:  # strict, and no CRC or counter handling at all
        mt.decode(mt.encode(vt, strict=True))
        me.decode(me.encode(ve, strict=True))

    return per_call_us(ours, 20000), per_call_us(theirs, 5000)


def bench_rk4() -> tuple[float, float]:
    from scipy.integrate import solve_ivp

    params = PlantParams()
    rk = RK4(arm_rhs, 4)
    u = (3.0, -1.0)

    def ours() -> None:
        x = [0.3, -0.6, 0.5, -1.0]
        for i in range(5000):
            rk.step(i * 2e-4, x, u, params, 2e-4)

    out = [0.0] * 4

    def f(t: float, x: np.ndarray) -> list[float]:
        arm_rhs(t, x, u, params, out)
        return list(out)

    def theirs() -> None:
        solve_ivp(f, (0.0, 1.0), [0.3, -0.6, 0.5, -1.0], method="DOP853", rtol=1e-10,
                  atol=1e-12)

    return per_call_us(ours, 1, 3) / 1e6, per_call_us(theirs, 1, 3) / 1e6


def bench_lockstep_inprocess(duration: float) -> float:
    from plant_emulator.node import PlantNodeConfig
    from uwarm_hil.simulation.inprocess import run_lockstep_virtual

    t0 = time.perf_counter()
    run_lockstep_virtual(ControllerConfig(), PlantNodeConfig(), duration)
    return duration / (time.perf_counter() - t0)


def bench_isolated(script: list[str], timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(isolated_command(script), capture_output=True, text=True,
                          timeout=timeout)


def bench_lockstep_two_processes(duration: float) -> float:
    with tempfile.TemporaryDirectory() as d:
        r = bench_isolated([sys.executable, "-m", "uwarm_hil.cli", "run", "--lockstep", "-i",
                            "udp_multicast", "--duration", str(duration), "--out", d,
                            "--quiet", "--no-realtime"])
        if r.returncode != 0:
            raise RuntimeError(r.stderr)
        s = json.loads((Path(d) / "controller_summary.json").read_text())
        t = np.loadtxt(Path(d) / "controller_timing.csv", delimiter=",", skiprows=1)
        wall = (t[-1, 2] - t[0, 2]) / 1e9  # first to last cycle, as the processes ran
        return s["cycles"] / 1000.0 / wall


def bench_latency(count: int) -> dict[str, float]:
    r = bench_isolated([sys.executable, "-m", "uwarm_hil.cli", "bustest", "-i",
                        "udp_multicast", "--count", str(count)])
    return dict(json.loads(r.stdout)["initiator"]["one_way_latency_us"])


def bench_lateness(rt: bool, seconds: float) -> dict[str, float]:
    code = f"""
import json, numpy as np, sys
sys.path.insert(0, {str(ROOT)!r})
from uwarm_common.timing import sleep_until, now_ns, acquire_realtime, RealtimeConfig
rep = acquire_realtime(RealtimeConfig(enabled={rt}))
n = {int(seconds * 1000)}; lat = np.zeros(n); start = now_ns() + 1_000_000
for k in range(n):
    d = start + k * 1_000_000; sleep_until(d); lat[k] = (now_ns() - d) / 1e3
print(json.dumps({{"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                  "max": float(lat.max()), "missed_over_1ms": int((lat > 1000).sum()),
                  "rt": rep}}))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    return dict(json.loads(r.stdout))


def campaign_cases(n: int) -> list[Any]:
    """N scenarios of the example campaign: three laws, +-30 % plant, currents, noise, loss."""
    from uwarm_hil.experiments.campaigns.spec import load_spec

    spec = load_spec(ROOT / "campaign.example.toml")
    return [spec.case(i % spec.n) for i in range(n)]


def bench_batch(n: int, duration: float, engines: tuple[str, ...]) -> tuple[list[float], float]:
    """CPU seconds per scenario: ([batch of n per engine], scalar ``simulate``), same run,
    one core.

    CPU time (process_time), not wall time: both sides are single-threaded and CPU-bound, and
    on this shared machine other jobs' load swings wall times by several times within a run.
    The scalar reference runs three scenarios (one per law) before and three after."""
    from uwarm_hil.simulation.batch.sim import simulate_batch

    cases = campaign_cases(n)

    def scalar() -> float:
        t0 = time.process_time()
        for c in cases[:3]:
            c.simulate(duration)
        return (time.process_time() - t0) / 3

    before = scalar()
    batch = []
    for engine in engines:
        simulate_batch(cases[:1], 0.01, engine=engine)  # numba: compile or load the cache
        t0 = time.process_time()
        simulate_batch(cases, duration, engine=engine)
        batch.append((time.process_time() - t0) / n)
    return batch, (before + scalar()) / 2


def bench_batch_memory(n: int, duration: float, engine: str) -> float:
    """Peak memory [MB] numpy and Python allocate while one batch of n runs (tracemalloc;
    the compiled loop allocates nothing of its own)."""
    import tracemalloc

    from uwarm_hil.simulation.batch.sim import simulate_batch

    cases = campaign_cases(n)
    simulate_batch(cases[:1], 0.01, engine=engine)
    tracemalloc.start()
    simulate_batch(cases, duration, engine=engine)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 1e6


def bench_first_call(cold: bool) -> float:
    """CPU seconds of a fresh process's first compiled batch call, minus its second call:
    with numba's on-disk cache, or (``cold``) with an empty cache folder, compiling."""
    code = f"""if True:
    import time, sys
    sys.path.insert(0, {str(ROOT / "tools")!r})
    import bench
    from uwarm_hil.simulation.batch.sim import simulate_batch
    cases = bench.campaign_cases(1)
    t0 = time.process_time(); simulate_batch(cases, 0.01, engine="numba")
    t1 = time.process_time(); simulate_batch(cases, 0.01, engine="numba")
    t2 = time.process_time(); print((t1 - t0) - (t2 - t1))
"""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache} if cold else None
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           env=env)
    return float(r.stdout.strip())


def first_call_row() -> tuple[str, str, str, str]:
    return ("batch simulator (numba), first call in a fresh process, CPU time",
            f"{bench_first_call(False):.1f} s with the disk cache",
            f"{bench_first_call(True):.1f} s compiling (empty cache)", "-")


def batch_rows(q: bool) -> list[tuple[str, str, str, str]]:
    from uwarm_hil.simulation.batch import jit

    engines = ("numba", "python") if jit.AVAILABLE else ("python",)
    rows = []
    d = 1.0 if q else 2.0
    for n in (256, 1024):
        per_engine, s = bench_batch(n, d, engines)
        for engine, b in zip(engines, per_engine, strict=True):
            rows.append((f"batch simulator ({engine}), {n} campaign scenarios x {d:g} s, one "
                         "core, CPU time", f"{b * 1e3:.1f} ms/scenario",
                         f"{s * 1e3:.0f} ms/scenario (scalar simulate)", f"{s / b:.1f}x"))
    if jit.AVAILABLE:
        rows.append(first_call_row())
    dm = 2.0 if q else 10.0
    mem = {n: bench_batch_memory(n, dm, engines[0]) for n in (256, 1024)}
    rows.append((f"batch memory per chunk, peak, {dm:g} s of motion ({engines[0]})",
                 ", ".join(f"N={n}: {m:.0f} MB" for n, m in mem.items()),
                 "includes the int16 torque trace, 4 B per scenario-period", "-"))
    return rows


def merge_rows(path: Path, rows: list[tuple[str, str, str, str]]) -> str:
    """Replace (or append) these rows in an existing BENCHMARKS.md, keeping the others."""
    lines = path.read_text().splitlines() if path.exists() else [
        "# Benchmarks", "", "| what | measured | reference (same run) | ratio |",
        "|---|---|---|---|"]
    # a row's key is its text before the first "," or "(": a rerun replaces older spellings
    prefixes = tuple(f"| {re.split(r'[,(]', r[0])[0].strip()}" for r in rows)
    lines = [ln for ln in lines if not ln.startswith(prefixes)]
    last = max(i for i, ln in enumerate(lines) if ln.startswith("|"))
    lines[last + 1:last + 1] = [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--only", choices=("batch",), help="run only this group; merge its rows")
    ap.add_argument("--out", default=str(ROOT / "BENCHMARKS.md"))
    args = ap.parse_args()
    q = args.quick
    if args.only == "batch":
        text = merge_rows(Path(args.out), batch_rows(q))
        print(text)
        Path(args.out).write_text(text)
        return 0
    rows: list[tuple[str, str, str, str]] = []
    law, law_ref = bench_law()
    rows.append(("law step (core, 2 joints)", f"{law:.1f} us", f"{law_ref:.0f} us "
                 "(same step, kfuzz by scikit-fuzzy compute())", f"{law_ref / law:.0f}x"))
    c, c_ref = bench_codec()
    rows.append(("codec: encode+decode both 1 kHz frames", f"{c:.1f} us",
                 f"{c_ref:.1f} us (cantools strict, no E2E)", f"{c_ref / c:.1f}x"))
    rk, rk_ref = bench_rk4()
    rows.append(("plant RK4, 1 s at 5 kHz", f"{rk * 1e3:.0f} ms",
                 f"{rk_ref * 1e3:.0f} ms (solve_ivp DOP853 rtol 1e-10)", f"{rk_ref / rk:.2f}x"))
    d = 5.0 if q else 20.0
    ip = bench_lockstep_inprocess(d)
    rows.append((f"lockstep {d:g} s, one process, virtual bus", f"{ip:.1f}x real time",
                 "real time", f"{ip:.1f}x"))
    tp = bench_lockstep_two_processes(d)
    rows.append((f"lockstep {d:g} s, two processes, isolated bus", f"{tp:.1f}x real time",
                 "real time", f"{tp:.1f}x"))
    lat = bench_latency(2000 if q else 10000)
    rows.append(("isolated-bus one-way latency", f"p50 {lat['p50']:.0f} us, p99 "
                 f"{lat['p99']:.0f} us", "1 ms control period",
                 f"{1000 / lat['p99']:.1f}x margin at p99"))
    s = 3.0 if q else 10.0
    no_rt = bench_lateness(False, s)
    rt = bench_lateness(True, s)
    rows.append((f"1 kHz sleep loop lateness, {s:g} s, SCHED_OTHER",
                 f"p50 {no_rt['p50']:.0f} us, p99 {no_rt['p99']:.0f} us, max "
                 f"{no_rt['max']:.0f} us", "-", "-"))
    rows.append((f"same with SCHED_FIFO+mlockall+gc frozen ({rt['rt'].get('sched_fifo', '?')})",
                 f"p50 {rt['p50']:.0f} us, p99 {rt['p99']:.0f} us, max {rt['max']:.0f} us",
                 "SCHED_OTHER", f"{no_rt['p99'] / max(rt['p99'], 1e-9):.1f}x lower p99"))
    rows += batch_rows(q)
    machine = (f"{platform.machine()}, {os.cpu_count()} CPUs, Python "
               f"{platform.python_version()}, {platform.platform()}")
    lines = ["# Benchmarks", "", f"Machine: {machine}. Run {time.strftime('%Y-%m-%d %H:%M')}; "
             "medians of repeats; a shared, noisy VM, so compare ratios.", "",
             "| what | measured | reference (same run) | ratio |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    text = "\n".join(lines) + "\n"
    print(text)
    Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
