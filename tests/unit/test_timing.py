"""Per-cycle logs survive SIGKILL; stats and histograms are what they say."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from uwarm_common.timing import CycleLog, histogram, percentiles, recover_partial

KILLER = """
import os, signal, sys
from uwarm_common.timing import CycleLog
log = CycleLog(1000, ("a", "b"), backing=sys.argv[1])
for k in range(137):
    r = log.row(); r[0] = k; r[1] = 2 * k
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_rows_survive_sigkill_of_the_writer(tmp_path) -> None:
    npy = tmp_path / "controller_timing.partial.npy"
    r = subprocess.run([sys.executable, "-c", KILLER, str(npy)])
    assert r.returncode == -9
    csv = recover_partial(npy)
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert csv.name == "controller_timing.csv"
    assert data.shape == (137, 2) and data[-1].tolist() == [136.0, 272.0]


def test_clean_save_removes_the_backing_file(tmp_path) -> None:
    log = CycleLog(10, ("x",), backing=tmp_path / "t.partial.npy")
    log.row()[0] = 1.5
    log.save_csv(tmp_path / "t.csv")
    assert not (tmp_path / "t.partial.npy").exists()
    assert (tmp_path / "t.csv").read_text().splitlines() == ["x", "1.5"]


def test_full_log_counts_dropped_rows() -> None:
    log = CycleLog(2, ("x",))
    assert log.row() is not None and log.row() is not None
    assert log.row() is None and log.dropped == 1


def test_percentiles_and_histogram() -> None:
    v = np.arange(1, 1001, dtype=float)
    p = percentiles(v)
    assert p["p50"] == 500.5 and p["max"] == 1000 and p["n"] == 1000
    h = histogram(np.array([0.5, 1.5, 1.7, 2500.0, 2e6]))
    assert h["counts"][:2] == [1, 2]  # 1 us bins below 1 ms
    assert 2500.0 in h["edges_us"]  # 100 us bins from 1 ms
    assert h["above_100ms"] == 1
