"""Running a campaign: chunks of scenarios through the batch simulator, here or on Dask.

A chunk is (spec, start, stop); ``run_chunk`` is a pure function of it, so the local process
pool and a Dask cluster run the very same tasks and any chunk can be re-run anywhere (Dask
re-runs the chunks of a lost worker; ``retries`` covers a task that raised).  Only the
metric rows travel back.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from concurrent.futures import as_completed
from dataclasses import dataclass
from typing import Any

import numpy as np

from uwarm_hil.experiments.campaigns.spec import Spec
from uwarm_hil.experiments.pool import interruptible_pool
from uwarm_hil.simulation.batch.sim import Engine, simulate_batch
from uwarm_hil.simulation.metrics import saturation_time_s, tracking_metrics

METRICS = ("percent_tracking_error", "max_error_rad", "max_error_1_rad", "max_error_2_rad",
           "rms_error_1_rad", "rms_error_2_rad", "chattering_tv_nm_per_s",
           "torque_hf_power_fraction", "torque_rms_1_nm", "torque_rms_2_nm", "torque_peak_1_nm",
           "torque_peak_2_nm", "saturation_time_s", "lyapunov_violations", "lyapunov_checked",
           "lyapunov_violation_rate", "diverged")
MAX_CHUNK = 1024


def flatten(m: dict[str, Any]) -> dict[str, Any]:
    """A metrics dict (lists per joint) as the table's flat columns."""
    return {
        "percent_tracking_error": m["percent_tracking_error"],
        "max_error_rad": max(m["max_error_rad"]),
        "max_error_1_rad": m["max_error_rad"][0], "max_error_2_rad": m["max_error_rad"][1],
        "rms_error_1_rad": m["rms_error_rad"][0], "rms_error_2_rad": m["rms_error_rad"][1],
        "chattering_tv_nm_per_s": m["chattering_tv_nm_per_s"],
        "torque_hf_power_fraction": m["torque_hf_power_fraction"],
        "torque_rms_1_nm": m["torque_rms_nm"][0], "torque_rms_2_nm": m["torque_rms_nm"][1],
        "torque_peak_1_nm": m["torque_peak_nm"][0], "torque_peak_2_nm": m["torque_peak_nm"][1],
        "saturation_time_s": m["saturation_time_s"],
        "lyapunov_violations": m["lyapunov_violations"],
        "lyapunov_checked": m["lyapunov_checked"],
        "lyapunov_violation_rate": m["lyapunov_violation_rate"],
        "diverged": m["diverged"],
    }


def _diverged_row() -> dict[str, Any]:
    row: dict[str, Any] = {k: math.nan for k in METRICS}
    row.update(lyapunov_violations=0, lyapunov_checked=0, diverged=True)
    return row


@dataclass
class ChunkResult:
    rows: list[dict[str, Any]]
    cpu_s: float  # the worker's CPU time for the chunk (load-independent cost)


def run_chunk(spec: Spec, start: int, stop: int, engine: Engine = "auto") -> ChunkResult:
    """Scenarios start..stop-1 through the batch simulator: one row each."""
    cpu0 = time.process_time()
    drawn = [spec.draw(i) for i in range(start, stop)]
    cases = [spec.case(i) for i in range(start, stop)]
    with np.errstate(all="ignore"):  # a diverging scenario is reported, not raised
        result = simulate_batch(cases, spec.duration_s, engine=engine)
    rows = []
    for i, (params, m) in enumerate(zip(drawn, result.metrics, strict=True)):
        metrics = _diverged_row() if m["diverged"] else flatten(m)
        rows.append({"index": start + i, **params, **metrics})
    return ChunkResult(rows, time.process_time() - cpu0)


def run_scalar(spec: Spec, index: int) -> dict[str, Any]:
    """Scenario ``index`` alone through the ordinary scalar simulation (``--only``)."""
    case = spec.case(index)
    params = spec.draw(index)
    try:
        r = case.simulate(spec.duration_s)
    except FloatingPointError:
        return {"index": index, **params, **_diverged_row()}
    tr = r.trace
    tau = tr[:, 7:9]
    m = tracking_metrics(r.col("t"), tr[:, 1:3], tr[:, 5:7], tau, r.period)
    m["saturation_time_s"] = saturation_time_s(tau, case.ctrl.law.tau_max, r.period)
    m["lyapunov_violations"] = r.lyapunov_violations
    m["lyapunov_checked"] = r.lyapunov_checked
    m["lyapunov_violation_rate"] = (r.lyapunov_violations / r.lyapunov_checked
                                    if r.lyapunov_checked else 0.0)
    m["diverged"] = False
    return {"index": index, **params, **flatten(m)}


def chunks(n: int, workers: int, chunk_size: int = 0) -> list[tuple[int, int]]:
    """Contiguous index ranges of ``chunk_size``, or else equal ones, a multiple of the
    worker count of them, at most MAX_CHUNK each (the batch is faster the larger N is)."""
    if not chunk_size:
        workers = max(1, workers)
        count = math.ceil(math.ceil(n / MAX_CHUNK) / workers) * workers
        chunk_size = max(1, math.ceil(n / count))
    return [(a, min(n, a + chunk_size)) for a in range(0, n, chunk_size)]


Chunk = tuple[int, int]


def run_local(spec: Spec, parts: list[Chunk], workers: int,
              engine: Engine = "auto") -> Iterator[ChunkResult]:
    if workers <= 1:
        for a, b in parts:
            yield run_chunk(spec, a, b, engine)
        return
    with interruptible_pool(workers) as pool:
        futures = [pool.submit(run_chunk, spec, a, b, engine) for a, b in parts]
        for f in as_completed(futures):
            yield f.result()


def run_dask(spec: Spec, parts: list[Chunk], address: str | None, local_workers: int,
             processes: bool = True, engine: Engine = "auto") -> Iterator[ChunkResult]:
    """On a Dask scheduler at ``address``, or on a LocalCluster of ``local_workers``."""
    from distributed import Client, LocalCluster
    from distributed import as_completed as dask_completed

    cluster = None
    if address is None:
        cluster = LocalCluster(n_workers=local_workers, threads_per_worker=1,
                               processes=processes, dashboard_address=None)
    client = Client(address if address is not None else cluster)
    try:
        futures = [client.submit(run_chunk, spec, a, b, engine,
                                 key=f"campaign-{spec.seed}-{a}-{b}",
                                 retries=3, pure=False) for a, b in parts]
        for f in dask_completed(futures):
            yield f.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
