"""The run's summary, written by whoever survives.

``uwarm-hil run`` without a bus re-runs itself inside an isolated namespace: the inner
launcher runs the nodes and writes ``summary.json``.  When it cannot (SIGKILL, an OOM kill,
a disk full when it tried), the outer launcher, still alive, writes one from what the run
folder holds: the nodes' own summaries (they stop in order when the inner one dies), their
logs (recovered from the partial files where a node did not save), and why the inner
launcher's summary is missing.  It also removes what a killed process left behind (the
summary room files, ``*.tmp``).
"""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from uwarm_common.netns import call_forwarding
from uwarm_common.runlog import (
    PARTIAL_SUFFIX,
    recover_partial,
    release_summary_room,
    remove_stale_rooms,
    reserve_summary_room,
    why,
    write_json,
)

NODE_KEYS = ("final_state", "fault", "stop_reason", "cycles", "steps", "save_errors",
             "log_error", "watchdog_trips")


def run_inner_launcher(isolated_argv: Sequence[str], run_dir: Path,
                       on_start: Callable[[int], object] | None = None) -> int:
    """Run the inner launcher (an ``isolated_command``) to its end; if it left no summary,
    write one.  Returns its exit status.  ``on_start(pid)``: see ``call_forwarding``."""
    started = time.time()
    reserve_summary_room(run_dir)  # room for ours if the disk fills during the run
    code = call_forwarding(isolated_argv, on_start)
    release_summary_room(run_dir)
    if code != 2:  # 2: refused before anything started; there is no run to summarise
        write_if_missing(run_dir, code, started)
    return code


def write_if_missing(run_dir: Path, code: int, started: float) -> bool:
    """True when this wrote ``summary.json`` (the inner launcher had not, since ``started``)."""
    path = run_dir / "summary.json"
    with contextlib.suppress(OSError):
        if path.stat().st_mtime >= started - 1.0:
            return False
    summary = survivor_summary(run_dir, code)
    try:
        write_json(path, summary)
    except OSError as exc:
        _say(f"error: {path} not written ({why(exc)}); the run's summary follows")
        _say(json.dumps(summary))
        return False
    _say(f"error: the launcher in the isolated namespace ended ({exit_text(code)}) without "
         f"a summary; {path} written from the nodes' summaries")
    return True


def survivor_summary(run_dir: Path, code: int) -> dict[str, Any]:
    problems = [f"the launcher in the isolated namespace ended ({exit_text(code)}) without "
                "writing its summary; this one was written by the outer launcher from what "
                "the nodes left"]
    for partial in sorted(run_dir.glob(f"*{PARTIAL_SUFFIX}")):
        name = partial.name.replace(PARTIAL_SUFFIX, ".csv")
        try:
            recovered = recover_partial(partial)
        except OSError as exc:
            problems.append(f"{name}: not recovered ({why(exc)}); rows stay in {partial.name}")
            continue
        problems.append(f"{name}: a node did not save its log" + (
            f" (recovered from {partial.name})" if recovered else " (lost)"))
    for tmp in run_dir.glob("*.tmp"):  # a write cut short by the kill
        with contextlib.suppress(OSError):
            tmp.unlink()
    remove_stale_rooms(run_dir)
    nodes: dict[str, Any] = {}
    for role in ("controller", "plant"):
        data = _read_json(run_dir / f"{role}_summary.json")
        if not data:
            problems.append(f"no {role}_summary.json (see {role}.log)")
        nodes[role] = {k: data[k] for k in NODE_KEYS if k in data}
        for error in data.get("save_errors", []):
            problems.append(f"{role}: {error}")
    return {"ok": False, "written_by": "outer launcher (the inner one left no summary)",
            "launcher_exit": code, "problems": problems, "nodes": nodes,
            "files": sorted(p.name for p in run_dir.iterdir() if p.is_file())}


def exit_text(code: int) -> str:
    if code > 128:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(code - 128).name}, exit {code}"
    return f"exit {code}"


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _say(line: str) -> None:
    with contextlib.suppress(OSError, ValueError):
        print(line, file=sys.stderr, flush=True)
