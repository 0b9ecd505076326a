"""Per-cycle records by name, in logs that grow with the run and survive a SIGKILL.

A role defines one record type (a slotted dataclass: each field named once); the loop sets
its attributes by name and appends it, which copies the values into a row.  Readers get columns
by name.  With a file, rows live in a memory-mapped file that is extended a chunk at a time
with ``posix_fallocate``: the disk blocks exist before a row is written, so a full disk is a
clean refusal (``error`` set, the append returns False) instead of a SIGBUS, and a node
killed with SIGKILL still leaves every row it appended.  A hidden last column marks written
rows (fallocated space reads as zero), so recovery needs no row count.

Saving never raises (``save_outputs``): a CSV that cannot be written (a full disk) leaves its
rows in the partial file, recoverable, and no ``*.tmp`` behind; the node's summary is
written anyway, from memory, into room reserved when the folder's first log was opened
(``SUMMARY_ROOM_BYTES``, released just before), and printed to stderr if even that fails;
the summary's ``save_errors`` and one line on stderr say what was not written and why.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import math
import mmap
import os
import struct
import sys
from collections.abc import Callable, Mapping
from operator import attrgetter
from pathlib import Path
from typing import Any

import numpy as np

CHUNK_ROWS = 4096  # growth step: ~0.5 MB for 15 columns; 4 s at 1 kHz
# rows a log may take at its start when the run says how many it will need (its growth then
# falls outside the run), up to 64 s at 1 kHz: ~8 MB for 15 columns, locked under mlockall
MAX_RESERVED_ROWS = 16 * CHUNK_ROWS
PARTIAL_SUFFIX = ".partial.f64"
# disk space kept free for a node's summary until it is saved (a summary is ~5-150 kB).
# Four processes keep one each (two launchers, two nodes): at 512 kB they took a whole
# 1 MB disk before the nodes started
SUMMARY_ROOM_BYTES = 160 * 1024
ROOM_PREFIX = ".summary-room-"


def record_fields(record_type: type) -> tuple[str, ...]:
    """The column names of a record dataclass, in order."""
    return tuple(f.name for f in dataclasses.fields(record_type))


def log_row(name: str, columns: str, doc: str, module: str) -> type[Any]:
    """A record type of float columns, NaN until set: a slotted dataclass whose fields are
    ``columns`` (names apart by white space) in that order, the CSV's column order.  Both
    nodes declare their rows so (one home for the shape; a misspelt name still raises, the
    slots have no room for it)."""
    fields = [(c, float, dataclasses.field(default=math.nan)) for c in columns.split()]
    row = dataclasses.make_dataclass(name, fields, slots=True,
                                     namespace={"__doc__": doc, "__module__": module})
    return row


class RecordLog:
    def __init__(self, fields: tuple[str, ...], path: str | Path | None = None,
                 chunk_rows: int = CHUNK_ROWS, expected_rows: int = 0) -> None:
        """``expected_rows``: what the run will append, if it knows (its duration): room
        for them is made now, before the loop, instead of a chunk at a time inside it."""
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
        first = min(max(expected_rows, 0), MAX_RESERVED_ROWS)
        self._first_rows = -(-first // chunk_rows) * chunk_rows if first else chunk_rows
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            reserve_summary_room(self.path.parent)
            self.path.with_suffix(".columns").write_text(",".join(fields) + "\n")
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        if not self._grow() and self._first_rows > chunk_rows:
            # no room for the whole run now: the room is made as it goes instead, and a disk
            # that fills is said where it happens, the rows before it kept (as without a size)
            os.ftruncate(self._fd, 0)
            self.error, self._first_rows = None, chunk_rows
            self._grow()

    def _grow(self) -> bool:
        rows = self.capacity + (self.chunk_rows if self.capacity else self._first_rows)
        size = rows * self._row.size
        if self._fd < 0:
            assert isinstance(self._buf, bytearray)
            self._buf.extend(bytes(size - len(self._buf)))
        else:
            start = self.capacity * self._row.size  # the rows before it have their blocks
            try:
                os.posix_fallocate(self._fd, start, size - start)
            except OSError as exc:
                what = "disk full" if exc.errno == errno.ENOSPC else exc.strerror
                self.error = f"{self.path}: cannot extend the log ({what})"
                return False
            if isinstance(self._buf, mmap.mmap):
                # mremap: only the new chunk is mapped (and, under mlockall, faulted in); a
                # fresh mapping of the whole file made each growth cost more as the run went
                # on (0.4 -> 0.75 ms at 7 chunks, in the real-time loop)
                self._buf.resize(size)
            else:
                self._buf = mmap.mmap(self._fd, size)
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
    """Write to a temp file and rename; on failure (OSError) no temp file is left."""
    tmp = Path(str(path) + ".tmp")
    try:
        np.savetxt(tmp, table, delimiter=",", header=",".join(fields), comments="",
                   fmt="%.17g")  # round-trips doubles exactly
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise


def write_json(path: str | Path, data: Any) -> None:
    """Atomic JSON (temp file and rename); on failure (OSError) no temp file is left."""
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2, default=_json_default) + "\n")
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return repr(obj)  # a summary must be written, even with a value JSON cannot hold


def why(exc: OSError) -> str:
    return "disk full" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))


# ------------------------------------------------------------------ room for the summary
_rooms: dict[Path, Path] = {}  # folder -> this process's reserve file in it


def reserve_summary_room(folder: Path) -> None:
    """Best effort, once per folder: keep room for this process's summary (a full disk
    later must not cost the summary)."""
    folder = Path(folder)
    if folder in _rooms:
        return
    room = folder / f"{ROOM_PREFIX}{os.getpid()}"
    try:
        fd = os.open(room, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            os.posix_fallocate(fd, 0, SUMMARY_ROOM_BYTES)
        finally:
            os.close(fd)
    except OSError:
        with contextlib.suppress(OSError):
            room.unlink(missing_ok=True)
        return
    _rooms[folder] = room


def release_summary_room(folder: Path) -> None:
    room = _rooms.pop(Path(folder), None)
    if room is not None:
        with contextlib.suppress(OSError):
            room.unlink(missing_ok=True)


def remove_stale_rooms(folder: Path) -> None:
    """Reserve files of processes that are gone (killed before saving)."""
    for room in Path(folder).glob(f"{ROOM_PREFIX}*"):
        pid = room.name.removeprefix(ROOM_PREFIX)
        if pid.isdigit() and not _alive(int(pid)):
            with contextlib.suppress(OSError):
                room.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ------------------------------------------------------------------ saving, never raising
def save_outputs(run_dir: str | Path, logs: Mapping[str, RecordLog], summary_name: str,
                 summary: Callable[[], dict[str, Any]]) -> list[str]:
    """A node's exit: each log as ``stem.csv``, then ``summary_name`` (with ``save_errors``).
    Never raises; returns what could not be written, each also one line on stderr."""
    d = Path(run_dir)
    errors: list[str] = []
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        errors.append(f"run folder {d}: {why(exc)}")
    for stem, log in logs.items():
        try:
            log.save_csv(d / f"{stem}.csv")
        except OSError as exc:
            log.close()  # the rows stay in the partial file (recover_partial)
            kept = f"; its {log.rows} rows stay in {log.path.name}" if log.path else ""
            errors.append(f"{stem}.csv not written ({why(exc)}){kept}")
    release_summary_room(d)
    try:
        data = summary()
    except Exception as exc:  # a bug must not cost the rest of the story
        data = {"summary_error": f"{type(exc).__name__}: {exc}"}
        errors.append(f"{summary_name}: the summary could not be made ({type(exc).__name__})")
    data["save_errors"] = list(errors)
    try:
        write_json(d / summary_name, data)
    except OSError as exc:
        errors.append(f"{summary_name} not written ({why(exc)}); it follows on stderr")
        _say(json.dumps(data, default=_json_default))
    for line in errors:
        _say(f"error: {line}")
    return errors


def _say(line: str) -> None:
    """One line on stderr; a stderr that cannot be written (a log on the full disk) is
    given up on, not raised."""
    with contextlib.suppress(OSError, ValueError):
        print(line, file=sys.stderr, flush=True)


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
    write_csv(out, fields, rows[:n, :-1])  # on OSError the partial file stays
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
