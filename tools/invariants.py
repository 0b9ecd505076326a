"""What must not change in a refactor: capture a checkout's deterministic outputs, compare two.

    python tools/invariants.py capture OUTDIR [--tree DIR] [--python PY] [--lock FILE]
                                              [--replay-from DIR] [--only ITEM ...]
    python tools/invariants.py compare DIR_A DIR_B

``capture`` runs the checkout's own commands (its venv's console scripts and tools; nothing
real-time: the lockstep runs use the isolated bus, ``--lock`` holds the machine's flock
around each of them) and writes one folder per item into OUTDIR, text only:

- ``help``: ``--help`` of every console script and every ``uwarm-hil`` command, ``--version``;
- ``paper``: ``uwarm-hil paper --no-plots``'s table files and its printout;
- ``lockstep-dbc``, ``-fd``, ``-cia402``: ``uwarm-hil run --lockstep --duration 2`` (the
  profile's flags; ``--fd`` with a fixed key): ``controller_trace.csv``, the other per-cycle
  files without the columns in DROPPED_COLUMNS, ``controller.log``, the sorted keys of the
  three summaries and their values but those in EXCLUDED_VALUES;
- ``replay-*``: ``uwarm-hil replay bus.log --rerun`` on that profile's recorded run;
- ``campaign``: the first 1,000 scenarios of the tree's campaigns/robustness_five_laws.toml
  (one worker): its scenario table as CSV (repr of every value), summary.json but its wall
  times;
- ``cycle_cost``: ``tools/cycle_cost.py --cycles 2000 --trace`` (2,300 cycles' torques).

A lockstep run's bus log carries wall-clock stamps and random epochs, so the replay of two
captures is comparable only on the same recording: capture the second with
``--replay-from FIRST`` (it re-runs FIRST's logs; ``input.sha256`` says which log was used).
Raw outputs and each command's stderr stay in OUTDIR/raw (not compared).

How fine each item is: the paper's and the campaign's numbers follow the torque as sent,
quantised to the wire's steps, so a change smaller than a step (a kfuzz 1e-15 or 1e-9 off)
may leave them identical; the lockstep traces (the law's own torques and kfuzz), replay and
cycle_cost's trace show it.

``compare`` prints, per item, ``identical`` or its first differing file and line (a CSV's
column); exit 0
only when every item of both captures is identical.
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rt_runs import held  # the machine's flock around one run

ROOT = Path(__file__).resolve().parents[1]
PROFILES = {"dbc": [], "fd": ["--fd", "--fd-key-file", "fd.key"],
            "cia402": ["--profile", "cia402"]}
FD_KEY = "000102030405060708090a0b0c0d0e0f\n"  # fixed: the same MACs and a replayable log
ENV = {"PYTHONHASHSEED": "0", "COLUMNS": "100", "LC_ALL": "C.UTF-8"}  # COLUMNS: help's width

# What differs between two lockstep runs of the same build (6 runs a profile compared), and
# why; every other column and value is compared.
DROPPED_COLUMNS = {
    # wall-clock times of each cycle; the feedback counter starts at the plant's random epoch
    "controller_timing.csv": {"deadline_ns", "wake_ns", "lateness_us", "period_us", "read_us",
                              "update_us", "write_us", "exec_us", "feedback_age_us",
                              "feedback_counter"},
    "plant_trace.csv": {"latency_us"},  # the encoder -> torque wall time
    # w0: the DBC frame's counter and CRC (random epoch); fd: w0, w2, w3 freshness and MAC
    "controller_torque_tx.csv": {"w0", "w2", "w3"},
    "plant_torque_rx.csv": {"w0", "w2", "w3"},
}
EXCLUDED_VALUES = {  # fnmatch patterns on "file:dotted.path" (a list's items as .N)
    "wall-clock times, rates and CPU shares": [
        "*timing_us.*", "*encoder_to_torque_latency_us.*", "*cpu_percent_of_one_core",
        "summary.json:active_s", "*.t_ns", "*:origin_ns"],
    "the host's load and steal while it ran": ["summary.json:host.*"],
    "the run folder's path": ["summary.json:run_dir"],
    # sent on the wall clock (status, surface, tracking, challenges and verdicts; CiA 402's
    # heartbeats and the library's own frames), and every total that counts them
    "frames on a wall-clock timer": [
        "summary.json:frames_on_bus.CONTROLLER_*", "summary.json:frames_on_bus.PLANT_CHALLENGE",
        "summary.json:frames_on_bus.PLANT_VERDICT", "summary.json:frames_on_bus.HEARTBEAT_*",
        "summary.json:bus_log.frames_logged", "*frames.accepted", "*frames.handled",
        "*frames.own_echo", "*frames.library_frames", "plant_summary.json:accepted",
        "plant_summary.json:handled", "plant_summary.json:other_node_traffic"],
    "the campaign's wall and CPU time": [
        "campaign:run.wall_time_s", "campaign:run.scenarios_per_s",
        "campaign:run.worker_cpu_time_s", "campaign:run.cpu_s_per_scenario"],
}
EXCLUDED = [p for ps in EXCLUDED_VALUES.values() for p in ps]

# the RESULTS.md study of all five laws, its first 1,000 scenarios (10 s each): ~40 s on one core
CAMPAIGN = ["campaigns/robustness_five_laws.toml", "--n", "1000"]
# the table as text: repr of every value (floats round-trip), in the table's row order
PARQUET_TO_CSV = """\
import sys, pyarrow.parquet as pq
t = pq.read_table(sys.argv[1])
print(",".join(t.column_names))
for row in t.to_pylist():
    print(",".join(repr(v) for v in row.values()))
"""


# --- normalising ---------------------------------------------------------------------------

def flatten(value: Any, path: str = "", lists: bool = True) -> Iterator[tuple[str, Any]]:
    """(dotted path, value) of a JSON value's leaves, in document order; a list of objects
    or lists item by item (``.N``) unless ``lists`` is false (how many items a list has is
    data, not a key: the events of a run, the other real-time processes on the host)."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from flatten(v, f"{path}.{k}" if path else str(k), lists)
    elif lists and isinstance(value, list) and any(isinstance(v, dict | list) for v in value):
        for i, v in enumerate(value):
            yield from flatten(v, f"{path}.{i}")
    else:
        yield path, value


def excluded(key: str) -> bool:
    return any(fnmatch.fnmatchcase(key, p) for p in EXCLUDED)


def summary_lines(files: dict[str, Path], tree: Path | None = None
                  ) -> tuple[list[str], list[str]]:
    """Sorted ``file:key`` lines (every key; a list is one) and ``file:key = value`` lines
    (the values kept), the checkout's own path in them written ``<tree>``."""
    keys, values = [], []
    for name, path in files.items():
        if not path.exists():
            continue
        data = json.loads(path.read_text())
        keys += [f"{name}:{key}" for key, _ in flatten(data, lists=False)]
        for key, v in flatten(data):
            text = json.dumps(v, sort_keys=True)
            if not excluded(f"{name}:{key}"):
                values.append(f"{name}:{key} = " +
                              (text.replace(str(tree), "<tree>") if tree else text))
    return sorted(keys), sorted(values)


def drop_columns(src: Path, dst: Path, drop: set[str]) -> None:
    with src.open(newline="") as fi, dst.open("w", newline="") as fo:
        rows = csv.reader(fi)
        header = next(rows)
        keep = [i for i, h in enumerate(header) if h not in drop]
        w = csv.writer(fo, lineterminator="\n")
        for row in [header, *rows]:
            w.writerow([row[i] for i in keep])


def write_lines(path: Path, lines: list[str]) -> None:
    path.write_text("".join(f"{s}\n" for s in lines))


# --- capturing -----------------------------------------------------------------------------

class Capture:
    def __init__(self, out: Path, tree: Path, python: Path, lock: str | None) -> None:
        self.out, self.tree, self.python, self.lock = out, tree, python, lock
        self.raw = out / "raw"
        self.raw.mkdir(parents=True, exist_ok=True)
        self.bin = python.parent
        self.env = {**os.environ, **ENV}

    def item(self, name: str) -> Path:
        d = self.out / name
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        return d

    def sh(self, argv: list[str], log: str, bus: bool = False) -> subprocess.CompletedProcess[str]:
        """Run in raw/ (relative default outputs land there); stderr kept in raw/LOG.err."""
        with held(self.lock if bus else None):
            p = subprocess.run(["nice", "-n", "19", *argv], cwd=self.raw, env=self.env,
                               text=True, capture_output=True, check=False)
        (self.raw / f"{log}.err").write_text(p.stderr)
        return p

    def cli(self, *args: str) -> list[str]:
        return [str(self.bin / "uwarm-hil"), *args]

    def help(self) -> None:
        d = self.item("help")
        scripts = tomllib.loads((self.tree / "pyproject.toml").read_text())["project"]["scripts"]
        top = self.sh(self.cli("--help"), "help-commands").stdout
        section = top.split("positional arguments:", 1)[-1].split("options:", 1)[0]
        commands = re.findall(r"^    ([a-z][\w-]*)", section, re.M)
        calls = [[s, "--help"] for s in sorted(scripts)] + [[s, "--version"] for s in
                                                             sorted(scripts)]
        calls += [["uwarm-hil", c, "--help"] for c in commands]
        for argv in calls:
            name = "_".join(w.strip("-") for w in argv)
            p = self.sh([str(self.bin / argv[0]), *argv[1:]], f"help-{name}")
            (d / f"{name}.txt").write_text(f"exit {p.returncode}\n{p.stdout}")

    def paper(self) -> None:
        d, raw = self.item("paper"), self.raw / "paper"
        shutil.rmtree(raw, ignore_errors=True)
        p = self.sh(self.cli("paper", "--no-plots", "--out", str(raw)), "paper")
        (d / "stdout.txt").write_text(f"exit {p.returncode}\n{p.stdout}")
        for f in sorted(raw.glob("*.json")) + sorted(raw.glob("*.md")):
            shutil.copy(f, d / f.name)

    def lockstep(self, profile: str) -> None:
        d, raw = self.item(f"lockstep-{profile}"), self.raw / f"lockstep-{profile}"
        shutil.rmtree(raw, ignore_errors=True)
        key = self.raw / "fd.key"
        key.write_text(FD_KEY)
        key.chmod(0o600)
        p = self.sh(self.cli("run", "--lockstep", "--duration", "2", *PROFILES[profile],
                             "--out", str(raw), "--quiet", "--no-report"), raw.name, bus=True)
        (d / "exit.txt").write_text(f"exit {p.returncode}\n")
        for name in ("controller_trace.csv", "controller.log"):
            if (raw / name).exists():
                shutil.copy(raw / name, d / name)
        for name, drop in DROPPED_COLUMNS.items():
            if (raw / name).exists():
                drop_columns(raw / name, d / name, drop)
        names = ("summary.json", "controller_summary.json", "plant_summary.json")
        keys, values = summary_lines({n: raw / n for n in names}, self.tree)
        write_lines(d / "summary_keys.txt", keys)
        write_lines(d / "summary_values.txt", values)

    def replay(self, profile: str, source: Path) -> None:
        d, raw = self.item(f"replay-{profile}"), self.raw / f"replay-{profile}"
        shutil.rmtree(raw, ignore_errors=True)
        log = source / "raw" / f"lockstep-{profile}" / "bus.log"
        if not log.exists():
            (d / "input.sha256").write_text(f"no recorded log {log.name}\n")
            return
        (d / "input.sha256").write_text(hashlib.sha256(log.read_bytes()).hexdigest() + "\n")
        key = ["--fd-key-file", "fd.key"] if profile == "fd" else []  # relative: no path in it
        p = self.sh(self.cli("replay", str(log), "--rerun", "--out", str(raw), *key), raw.name)
        (d / "stdout.txt").write_text(f"exit {p.returncode}\n{p.stdout}")
        for f in sorted(raw.glob("*")):
            shutil.copy(f, d / f.name)

    def campaign(self) -> None:
        d, raw = self.item("campaign"), self.raw / "campaign"
        shutil.rmtree(raw, ignore_errors=True)
        spec, *flags = CAMPAIGN  # copied: the summary names the spec's path as given
        shutil.copy(self.tree / spec, self.raw / "campaign.toml")
        # one worker: the summary is computed over the rows in the order the chunks finish
        p = self.sh(self.cli("campaign", "campaign.toml", *flags, "--out", str(raw),
                             "--workers", "1"), "campaign")
        (d / "exit.txt").write_text(f"exit {p.returncode}\n{p.stdout}")
        table = raw / "scenarios.parquet"
        if table.exists():
            t = self.sh([str(self.python), "-c", PARQUET_TO_CSV, str(table)], "campaign-table")
            (d / "scenarios.csv").write_text(t.stdout)
        elif (raw / "scenarios.csv").exists():
            shutil.copy(raw / "scenarios.csv", d / "scenarios.csv")
        keys, values = summary_lines({"campaign": raw / "summary.json"}, self.tree)
        write_lines(d / "summary_keys.txt", keys)
        write_lines(d / "summary_values.txt", values)

    def cycle_cost(self) -> None:
        d = self.item("cycle_cost")
        p = self.sh([str(self.python), str(self.tree / "tools" / "cycle_cost.py"), "--cycles",
                     "2000", "--trace", str(d / "trace.txt")], "cycle_cost")
        (d / "exit.txt").write_text(f"exit {p.returncode}\n")


ITEMS = ["help", "paper", *(f"lockstep-{p}" for p in PROFILES), *(f"replay-{p}" for p in PROFILES),
         "campaign", "cycle_cost"]


def _commit(tree: Path) -> str:
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(tree), *args], text=True, capture_output=True,
                              check=False).stdout.strip()

    dirty = " with uncommitted changes" if git("status", "--porcelain") else ""
    return git("rev-parse", "HEAD") + dirty


def capture(a: argparse.Namespace) -> int:
    tree = a.tree.resolve()
    python = a.python or tree / ".venv" / "bin" / "python"
    c = Capture(a.out.resolve(), tree, python, a.lock)
    source = (a.replay_from or a.out).resolve()
    log = c.raw / "capture.json"  # what was captured from where, and how long it took
    info: dict[str, Any] = json.loads(log.read_text()) if log.exists() else {"seconds": {}}
    info.update(tree=str(tree), commit=_commit(tree), replay_from=str(source))
    for name in a.only or ITEMS:
        t0 = time.monotonic()
        kind, _, profile = name.partition("-")
        if kind == "lockstep":
            c.lockstep(profile)
        elif kind == "replay":
            c.replay(profile, source)
        else:
            getattr(c, name)()
        info["seconds"][name] = round(time.monotonic() - t0, 1)
        print(f"{name}: {info['seconds'][name]} s", file=sys.stderr)
    log.write_text(json.dumps(info, indent=1) + "\n")
    return 0


# --- comparing -----------------------------------------------------------------------------

def files_of(item: Path) -> set[str]:
    return {str(f.relative_to(item)) for f in item.rglob("*") if f.is_file()}


def first_difference(a: Path, b: Path) -> str | None:
    """None when equal, else where the two files first differ."""
    if a.read_bytes() == b.read_bytes():
        return None
    la, lb = a.read_text(errors="replace").splitlines(), b.read_text(errors="replace").splitlines()
    for i, (x, y) in enumerate(zip(la, lb, strict=False)):
        if x != y:
            return f"line {i + 1}{_column(a, la[0], x, y)}:\n    A: {x[:200]}\n    B: {y[:200]}"
    if len(la) != len(lb):
        return f"{len(la)} lines against {len(lb)}"
    return "the same lines, other bytes (line endings or the last newline)"


def _column(path: Path, header: str, x: str, y: str) -> str:
    """In a CSV row: which column differs first (its name), and its two values."""
    if path.suffix != ".csv":
        return ""
    names, xs, ys = (next(csv.reader([t])) for t in (header, x, y))
    j = next((j for j, (u, v) in enumerate(zip(xs, ys, strict=False)) if u != v), None)
    if j is None or j >= len(names):
        return ""
    return f", column {names[j]} ({xs[j]} against {ys[j]})"


def compare_item(a: Path, b: Path) -> list[str]:
    """Every difference of one item as a line (empty: identical)."""
    if not (a.is_dir() and b.is_dir()):
        return [f"only in {'A' if a.is_dir() else 'B'}"]
    fa, fb = files_of(a), files_of(b)
    out = [f"{f}: only in {'A' if f in fa else 'B'}" for f in sorted(fa ^ fb)]
    for f in sorted(fa & fb):
        if (d := first_difference(a / f, b / f)) is not None:
            hint = ("\n    (other recordings: capture B with --replay-from A)"
                    if f == "input.sha256" else "")
            out.append(f"{f}: {d}{hint}")
    return out


def compare(a: Path, b: Path) -> int:
    names = sorted({p.name for d in (a, b) if d.is_dir() for p in d.iterdir()
                    if p.is_dir() and p.name != "raw"})
    if not names:
        print("no captured items", file=sys.stderr)
        return 2
    bad = 0
    for name in names:
        diffs = compare_item(a / name, b / name)
        print(f"{name}: {'identical' if not diffs else 'DIFFERS'}")
        for line in diffs[:5]:
            print(f"  {line}")
        if len(diffs) > 5:
            print(f"  ... and {len(diffs) - 5} more files")
        bad += bool(diffs)
    print(f"{len(names) - bad} of {len(names)} items identical")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture", help="capture a checkout's invariants into OUTDIR")
    c.add_argument("out", type=Path, metavar="OUTDIR")
    c.add_argument("--tree", type=Path, default=ROOT, help="the checkout (default: this one)")
    c.add_argument("--python", type=Path, help="its interpreter (default: TREE/.venv/bin/python)")
    c.add_argument("--lock", help="hold this flock around each bus run (the machine's rule)")
    c.add_argument("--replay-from", type=Path, metavar="DIR",
                   help="replay the runs recorded by this capture (default: OUTDIR's own)")
    c.add_argument("--only", nargs="+", choices=ITEMS, metavar="ITEM", help=", ".join(ITEMS))
    k = sub.add_parser("compare", help="compare two captures item by item")
    k.add_argument("a", type=Path, metavar="DIR_A")
    k.add_argument("b", type=Path, metavar="DIR_B")
    a = p.parse_args(argv)
    return capture(a) if a.cmd == "capture" else compare(a.a, a.b)


if __name__ == "__main__":
    sys.exit(main())
