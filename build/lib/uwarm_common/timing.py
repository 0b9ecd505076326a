"""Fixed-rate loop timing: absolute-deadline sleep, real-time privileges, per-cycle log, stats.

Sleeping to *absolute* deadlines (clock_nanosleep TIMER_ABSTIME on CLOCK_MONOTONIC) keeps
the rate exact; relative sleeps drift by their own overhead (~7 % here).  An optional short
spin tail trims wake lateness without a 100 % busy-wait (which SCHED_FIFO throttles).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import json
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uwarm_common.config import require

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

    def __post_init__(self) -> None:
        require(1 <= self.priority <= 99, f"priority = {self.priority}: expected 1..99")
        require(0 <= self.spin_us <= 500, f"spin_us = {self.spin_us}: expected 0..500")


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


# Per-cycle record: one row per control period, columns fixed.
CYCLE_COLUMNS = (
    "cycle",  # period index k (deadlines are start + k * period)
    "deadline_ns",  # scheduled wake (CLOCK_MONOTONIC)
    "wake_ns",  # actual wake
    "lateness_us",  # wake - deadline
    "period_us",  # wake - previous wake
    "read_us",  # drain bus + decode
    "update_us",  # law
    "write_us",  # encode + send
    "exec_us",  # read + update + write
    "feedback_age_us",  # wake - arrival of the feedback frame used
    "feedback_counter",  # alive counter of that feedback frame (-1 none)
    "missed",  # periods skipped before this one
    "rejected",  # frames rejected during this read
    "state",  # controller state after the update
)


class CycleLog:
    """Preallocated per-cycle arrays; the loop writes values, never appends.

    With ``backing`` the array lives in a memory-mapped ``.npy`` file: every row written is
    in the page cache at once, so a node killed with SIGKILL still leaves its rows on disk
    (unwritten rows stay NaN).  ``save_csv`` removes the file after a clean save.
    """

    def __init__(self, capacity: int, columns: tuple[str, ...] = CYCLE_COLUMNS,
                 backing: str | Path | None = None) -> None:
        self.columns = columns
        self.backing = Path(backing) if backing is not None else None
        shape = (capacity, len(columns))
        self.data: np.ndarray
        if self.backing is not None:
            self.backing.parent.mkdir(parents=True, exist_ok=True)
            self.data = np.lib.format.open_memmap(self.backing, mode="w+", dtype=np.float64,
                                                  shape=shape)
            self.data[:] = np.nan
            self.backing.with_suffix(".columns").write_text(",".join(columns) + "\n")
        else:
            self.data = np.full(shape, np.nan)
        self.rows = 0
        self.capacity = capacity
        self.dropped = 0  # rows that did not fit (counted, not silently lost)

    def row(self) -> np.ndarray | None:
        if self.rows >= self.capacity:
            self.dropped += 1
            return None
        r = self.data[self.rows]
        self.rows += 1
        return r

    def table(self) -> np.ndarray:
        return self.data[: self.rows]

    def column(self, name: str) -> np.ndarray:
        return self.table()[:, self.columns.index(name)]

    def save_csv(self, path: str | Path) -> None:
        tmp = Path(str(path) + ".tmp")
        np.savetxt(tmp, self.table(), delimiter=",", header=",".join(self.columns),
                   comments="", fmt="%.17g")  # round-trips doubles exactly
        os.replace(tmp, path)
        if self.backing is not None and self.backing.exists():
            self.backing.unlink()
            self.backing.with_suffix(".columns").unlink(missing_ok=True)


def recover_partial(npy: str | Path) -> Path:
    """A killed node's memory-mapped log -> the CSV it would have written (NaN rows cut)."""
    src = Path(npy)
    data = np.load(src, mmap_mode="r")
    written = ~np.all(np.isnan(data), axis=1)
    n = int(np.nonzero(written)[0][-1]) + 1 if written.any() else 0
    columns = src.with_suffix(".columns").read_text().strip()
    out = src.with_name(src.name.replace(".partial.npy", ".csv"))
    np.savetxt(out, np.asarray(data[:n]), delimiter=",", header=columns, comments="",
               fmt="%.17g")
    return out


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


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Write to a temp file and rename: a reader never sees half a file."""
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n")
    os.replace(tmp, p)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
