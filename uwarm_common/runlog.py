"""Per-cycle records by name, in logs that grow with the run and survive a SIGKILL.

A role defines one record type (a slotted dataclass: each field named once); the loop sets
its attributes by name and appends it, which copies the values into a row.  Readers get columns
by name.  With a file, rows live in a memory-mapped file that is extended a chunk at a time
with ``posix_fallocate``: the disk blocks exist before a row is written, so a full disk is a
clean refusal (``error`` set, the append returns False) instead of a SIGBUS, and a node
killed with SIGKILL still leaves every row it appended.  A hidden last column marks written
rows (fallocated space reads as zero), so recovery needs no row count.
"""

from __future__ import annotations

import dataclasses
import errno
import mmap
import os
import struct
from operator import attrgetter
from pathlib import Path
from typing import Any

import numpy as np

CHUNK_ROWS = 4096  # growth step: ~0.5 MB for 15 columns; 4 s at 1 kHz
PARTIAL_SUFFIX = ".partial.f64"


def record_fields(record_type: type) -> tuple[str, ...]:
    """The column names of a record dataclass, in order."""
    return tuple(f.name for f in dataclasses.fields(record_type))


class RecordLog:
    def __init__(self, fields: tuple[str, ...], path: str | Path | None = None,
                 chunk_rows: int = CHUNK_ROWS) -> None:
        self.fields = fields
        getter = attrgetter(*fields)  # one name: a value, not a tuple
        self._values = getter if len(fields) > 1 else (lambda r: (getter(r),))
        self.width = len(fields) + 1  # + the "written" mark
        self._row = struct.Struct(f"<{self.width}d")  # one packed row: no numpy in the loop
        self.chunk_rows = chunk_rows
        self.rows = 0
        self.capacity = 0
        self.dropped = 0  # rows that could not be kept (counted, never silent)
        self.error: str | None = None  # why rows are being dropped
        self.path = Path(path) if path is not None else None
        self._fd = -1
        self._buf: mmap.mmap | bytearray = bytearray()
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.with_suffix(".columns").write_text(",".join(fields) + "\n")
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        self._grow()

    def _grow(self) -> bool:
        rows = self.capacity + self.chunk_rows
        size = rows * self._row.size
        if self._fd < 0:
            assert isinstance(self._buf, bytearray)
            self._buf.extend(bytes(size - len(self._buf)))
        else:
            try:
                os.posix_fallocate(self._fd, 0, size)
            except OSError as exc:
                what = "disk full" if exc.errno == errno.ENOSPC else exc.strerror
                self.error = f"{self.path}: cannot extend the log ({what})"
                return False
            old = self._buf
            self._buf = mmap.mmap(self._fd, size)
            if isinstance(old, mmap.mmap):
                old.close()
        self.capacity = rows
        return True

    def append(self, record: Any) -> bool:
        if self.rows >= self.capacity and (self.error is not None or not self._grow()):
            self.dropped += 1
            return False
        self._row.pack_into(self._buf, self.rows * self._row.size, *self._values(record), 1.0)
        self.rows += 1
        return True

    def table(self) -> np.ndarray:
        """The rows written so far (a copy: the log may grow or close under a view)."""
        data = np.frombuffer(self._buf, dtype="<f8", count=self.rows * self.width)
        return data.reshape(self.rows, self.width)[:, :-1].copy()

    def column(self, name: str) -> np.ndarray:
        return self.table()[:, self.fields.index(name)]

    def save_csv(self, path: str | Path) -> None:
        write_csv(path, self.fields, self.table())
        self.close(remove=True)

    def close(self, remove: bool = False) -> None:
        if isinstance(self._buf, mmap.mmap):
            kept = bytearray(self._buf[: self.rows * self._row.size])  # readable after closing
            self._buf.close()
            self._buf = kept
            self.capacity = self.rows
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
        if remove and self.path is not None:
            self.path.unlink(missing_ok=True)
            self.path.with_suffix(".columns").unlink(missing_ok=True)


def write_csv(path: str | Path, fields: tuple[str, ...] | list[str], table: np.ndarray) -> None:
    tmp = Path(str(path) + ".tmp")
    np.savetxt(tmp, table, delimiter=",", header=",".join(fields), comments="",
               fmt="%.17g")  # round-trips doubles exactly
    os.replace(tmp, path)


def recover_partial(partial: str | Path) -> Path | None:
    """A killed node's log file -> the CSV it would have written; None if nothing usable.

    Tolerates every state a kill can leave: no columns file yet, an empty or short file."""
    src = Path(partial)
    columns_file = src.with_suffix(".columns")
    try:
        fields = columns_file.read_text().strip().split(",")
        raw = np.fromfile(src, dtype=np.float64)
    except (OSError, ValueError):
        return None
    if not fields or fields == [""]:
        return None
    width = len(fields) + 1
    rows = raw[: raw.size // width * width].reshape(-1, width)
    unwritten = np.nonzero(rows[:, -1] != 1.0)[0]
    n = int(unwritten[0]) if unwritten.size else len(rows)
    out = src.with_name(src.name.replace(PARTIAL_SUFFIX, ".csv"))
    write_csv(out, fields, rows[:n, :-1])
    src.unlink(missing_ok=True)
    columns_file.unlink(missing_ok=True)
    return out


@dataclasses.dataclass(slots=True)
class FrameBytes:
    """One cyclic frame's payload, byte-exact, as four little-endian 32-bit words (bytes
    0..15; a classic frame leaves w2 and w3 zero): what a node sent or accepted, so a test
    can check that a receiver applied only frames its peer sent."""

    w0: float = 0.0
    w1: float = 0.0
    w2: float = 0.0
    w3: float = 0.0


def fill_frame_bytes(record: FrameBytes, data: bytes | bytearray) -> FrameBytes:
    x = int.from_bytes(data[:16], "little")
    record.w0, record.w1 = x & 0xFFFFFFFF, (x >> 32) & 0xFFFFFFFF
    record.w2, record.w3 = (x >> 64) & 0xFFFFFFFF, (x >> 96) & 0xFFFFFFFF
    return record
