"""Fixed-rate loop timing: absolute-deadline sleep, real-time privileges, per-cycle log, stats.

Sleeping to *absolute* deadlines (clock_nanosleep TIMER_ABSTIME on CLOCK_MONOTONIC) keeps
the rate exact; relative sleeps drift by their own overhead (~7 % here).  An optional short
spin tail trims wake lateness without a 100 % busy-wait (which SCHED_FIFO throttles).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from uwarm_common.config import Bounds, Range, check_bounds

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
MCL_CURRENT = 1
MCL_FUTURE = 2

_libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_clock_nanosleep = _libc.clock_nanosleep
_clock_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec),
                             ctypes.c_void_p]
_clock_nanosleep.restype = ctypes.c_int
_ts = _Timespec()
_ts_ref = ctypes.byref(_ts)

now_ns = time.monotonic_ns  # CLOCK_MONOTONIC: shared by all processes of this machine


def sleep_until(deadline_ns: int, spin_ns: int = 0) -> None:
    """Sleep to an absolute CLOCK_MONOTONIC deadline; spin the last ``spin_ns``."""
    target = deadline_ns - spin_ns
    if target > now_ns():
        _ts.tv_sec, _ts.tv_nsec = divmod(target, 1_000_000_000)
        while _clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, _ts_ref, None) == 4:  # EINTR
            pass
    while spin_ns and now_ns() < deadline_ns:
        pass


@dataclass(frozen=True)
class RealtimeConfig:
    enabled: bool = True
    priority: int = 80  # SCHED_FIFO priority
    lock_memory: bool = True  # mlockall(MCL_CURRENT | MCL_FUTURE)
    freeze_gc: bool = True  # gc.freeze() + gc.disable(): no collector pauses in the loop
    cpu: int = -1  # pin to this CPU; -1 = leave
    # spin tail before each deadline: keeps the core out of idle states so the wake is on
    # time (p50 lateness ~1 us instead of ~45 us here) at ~10 % of a core; 0 = pure sleep
    spin_us: int = 100
    warm_cache: bool = True  # rehearse the law at the start of the spin tail (controller)

    BOUNDS: ClassVar[Bounds] = {"priority": Range(1, 99), "spin_us": Range(0, 500, unit="us"),
                                "cpu": Range(-1, 1023)}  # CPU_SETSIZE; -1: leave

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)


def acquire_realtime(cfg: RealtimeConfig) -> dict[str, str]:
    """Try each privilege once; report what is in force ("ok") or why not."""
    report: dict[str, str] = {}
    if not cfg.enabled:
        return {"realtime": "disabled by config"}
    if cfg.cpu >= 0:
        try:
            os.sched_setaffinity(0, {cfg.cpu})
            report["affinity"] = f"ok (cpu {cfg.cpu})"
        except OSError as exc:
            report["affinity"] = f"refused: {exc.strerror}"
    if cfg.lock_memory:
        if _libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            report["mlockall"] = "ok"
        else:
            report["mlockall"] = f"refused: {os.strerror(ctypes.get_errno())}"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.priority))
        report["sched_fifo"] = f"ok (priority {cfg.priority})"
    except OSError as exc:
        report["sched_fifo"] = f"refused: {exc.strerror}"
    if cfg.freeze_gc:
        gc.collect()
        gc.freeze()
        gc.disable()
        report["gc"] = "frozen and disabled"
    return report


class CpuMeter:
    """CPU time of this process over a wall-clock span, as a percentage of one core."""

    def __init__(self) -> None:
        self.start()

    def start(self) -> None:
        t = os.times()
        self._cpu0 = t.user + t.system
        self._wall0 = time.monotonic()

    def percent(self) -> float:
        t = os.times()
        wall = time.monotonic() - self._wall0
        return 100.0 * (t.user + t.system - self._cpu0) / wall if wall > 0 else 0.0


def release_realtime() -> None:
    gc.enable()
    gc.unfreeze()


@contextmanager
def realtime_privileges(cfg: RealtimeConfig) -> Iterator[dict[str, str]]:
    """``acquire_realtime`` for the body of a loop; the collector is back afterwards."""
    report = acquire_realtime(cfg)
    try:
        yield report
    finally:
        release_realtime()


PERCENTILES = (50.0, 90.0, 99.0, 99.9)


def percentiles(values: np.ndarray) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"n": 0}
    out: dict[str, float] = {"n": int(v.size)}
    for p in PERCENTILES:
        out[f"p{p:g}"] = float(np.percentile(v, p))
    out["max"] = float(v.max())
    out["min"] = float(v.min())
    out["mean"] = float(v.mean())
    return out


def histogram_edges_us() -> np.ndarray:
    """1 us bins to 1 ms, then 100 us bins to 10 ms, then 1 ms bins to 100 ms."""
    return np.concatenate([np.arange(0, 1000, 1.0), np.arange(1000, 10000, 100.0),
                           np.arange(10000, 100001, 1000.0)])


def histogram(values_us: np.ndarray) -> dict[str, Any]:
    v = np.asarray(values_us, dtype=float)
    v = v[np.isfinite(v)]
    edges = histogram_edges_us()
    counts, _ = np.histogram(np.clip(v, edges[0], edges[-1]), bins=edges)
    nz = np.nonzero(counts)[0]
    return {"edges_us": [float(edges[i]) for i in nz], "counts": [int(counts[i]) for i in nz],
            "below_0": int(np.sum(v < 0)), "above_100ms": int(np.sum(v > edges[-1]))}


