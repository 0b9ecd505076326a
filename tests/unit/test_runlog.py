"""Per-cycle logs: named columns, growth a chunk at a time, SIGKILL and full-disk survival."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from tests.small_disk import run_on_small_disk
from uwarm_common.runlog import RecordLog, record_fields, recover_partial
from uwarm_common.timing import histogram, percentiles


@dataclass(slots=True)
class Row:
    a: float = math.nan
    b: float = math.nan


KILLER = """
import os, signal, sys
from dataclasses import dataclass
from uwarm_common.runlog import RecordLog

@dataclass(slots=True)
class Row:
    a: float = 0.0
    b: float = 0.0

log = RecordLog(("a", "b"), sys.argv[1], chunk_rows=1000)
row = Row()
for k in range(int(sys.argv[2])):
    row.a, row.b = k, 2 * k
    log.append(row)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_columns_are_written_by_name() -> None:
    log = RecordLog(record_fields(Row))
    row = Row()
    row.b, row.a = 2.0, 1.0
    log.append(row)
    assert log.column("a").tolist() == [1.0] and log.column("b").tolist() == [2.0]


@pytest.mark.parametrize("rows", [0, 137, 3500])  # 3500: the file grew three times
def test_rows_survive_sigkill_of_the_writer(tmp_path, rows: int) -> None:
    partial = tmp_path / "controller_timing.partial.f64"
    r = subprocess.run([sys.executable, "-c", KILLER, str(partial), str(rows)])
    assert r.returncode == -9
    csv = recover_partial(partial)
    assert csv is not None and csv.name == "controller_timing.csv"
    lines = csv.read_text().splitlines()
    assert lines[0] == "a,b" and len(lines) == rows + 1
    if rows:
        assert lines[-1] == f"{rows - 1},{2 * (rows - 1)}"


def test_recovery_of_a_log_killed_before_its_first_row(tmp_path) -> None:
    partial = tmp_path / "plant_trace.partial.f64"
    partial.write_bytes(b"")  # killed between creating the file and naming its columns
    assert recover_partial(partial) is None
    partial.with_suffix(".columns").write_text("a,b\n")
    partial.write_bytes(b"\x00" * 20)  # half a row of zeros
    csv = recover_partial(partial)
    assert csv is not None and csv.read_text().splitlines() == ["a,b"]


def test_clean_save_removes_the_backing_file(tmp_path) -> None:
    log = RecordLog(("a", "b"), tmp_path / "t.partial.f64")
    log.append(Row(1.5, 2.5))
    log.save_csv(tmp_path / "t.csv")
    assert not (tmp_path / "t.partial.f64").exists()
    assert (tmp_path / "t.csv").read_text().splitlines() == ["a,b", "1.5,2.5"]


def test_in_memory_log_grows() -> None:
    log = RecordLog(("a", "b"), chunk_rows=3)
    for k in range(10):
        assert log.append(Row(k, k))
    assert log.rows == 10 and log.dropped == 0 and log.column("a")[-1] == 9


FULL_DISK = """
import sys
from dataclasses import dataclass
from uwarm_common.runlog import RecordLog

@dataclass(slots=True)
class Row:
    a: float = 0.0

log = RecordLog(("a",), sys.argv[1] + "/t.partial.f64", chunk_rows=10000)
ok = sum(log.append(Row(k)) for k in range(100000))
print(ok, log.dropped, log.error)
"""


def test_full_disk_is_a_refusal_not_a_sigbus(tmp_path) -> None:
    r = run_on_small_disk(tmp_path, FULL_DISK, "1m")
    assert r.returncode == 0, r.stderr  # no SIGBUS (rc -7 / 135)
    ok, dropped, *error = r.stdout.split()
    assert int(ok) + int(dropped) == 100000 and 0 < int(ok) < 100000
    assert "disk full" in " ".join(error)


def test_percentiles_and_histogram() -> None:
    v = np.arange(1, 1001, dtype=float)
    p = percentiles(v)
    assert p["p50"] == 500.5 and p["max"] == 1000 and p["n"] == 1000
    h = histogram(np.array([0.5, 1.5, 1.7, 2500.0, 2e6]))
    assert h["counts"][:2] == [1, 2]  # 1 us bins below 1 ms
    assert 2500.0 in h["edges_us"]  # 100 us bins from 1 ms
    assert h["above_100ms"] == 1


def test_a_log_told_its_length_makes_room_before_the_loop(tmp_path) -> None:
    from uwarm_common.runlog import CHUNK_ROWS, MAX_RESERVED_ROWS

    log = RecordLog(("a", "b"), tmp_path / "x.partial.f64", expected_rows=3 * CHUNK_ROWS + 1)
    assert log.capacity == 4 * CHUNK_ROWS  # whole chunks, made now
    grows = []
    log._grow = lambda: grows.append(1) or False  # type: ignore[method-assign]
    row = type("Row", (), {"a": 1.0, "b": 2.0})()
    assert all(log.append(row) for _ in range(3 * CHUNK_ROWS + 1))
    assert grows == [] and log.rows == 3 * CHUNK_ROWS + 1
    log.close(remove=True)
    # an hour's run does not lock an hour of rows at its start: the cap, then chunks
    assert RecordLog(("a",), expected_rows=3_600_000).capacity == MAX_RESERVED_ROWS
    assert RecordLog(("a",)).capacity == CHUNK_ROWS


def test_no_room_for_the_whole_run_makes_room_as_it_goes(tmp_path, monkeypatch) -> None:
    """The room for a run's rows is made before the loop when the disk has it; a disk that
    cannot hold the whole run still takes rows a chunk at a time (and says it is full where
    it fills), as a log without a size does."""
    import errno
    import os

    from uwarm_common import runlog
    from uwarm_common.runlog import CHUNK_ROWS

    real = os.posix_fallocate
    room = 2 * CHUNK_ROWS * 3 * 8  # two chunks of rows of 3 doubles

    def small_disk(fd: int, offset: int, length: int) -> None:
        if offset + length > room:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd, offset, length)

    monkeypatch.setattr(runlog.os, "posix_fallocate", small_disk)
    log = RecordLog(("a", "b"), tmp_path / "x.partial.f64", expected_rows=10 * CHUNK_ROWS)
    assert log.error is None and log.capacity == CHUNK_ROWS
    row = type("Row", (), {"a": 1.0, "b": 2.0})()
    kept = sum(log.append(row) for _ in range(3 * CHUNK_ROWS))
    assert kept == 2 * CHUNK_ROWS and log.dropped == CHUNK_ROWS
    assert log.error is not None and "disk full" in log.error
    log.close(remove=True)
