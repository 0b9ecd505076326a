"""RESULTS.md's tables that ``uwarm-hil results`` regenerates whole, between markers.

A table stands between ``<!-- table: NAME -->`` and ``<!-- end table -->``; its entry
renders the markdown from the runs that produce it, and ``check`` compares it with the file
line by line (a stale table is reported with its first differing line, old -> new).

- ``compare (ideal / encoder)``: ``uwarm-hil compare``, recomputed (the compiled batch
  simulator, ~40 s for both).
- ``fair``: tools/fair_compare.py's tuned knobs (docs/data/fair/tuned.json) run again on the
  design and held-out cases with the three estimators (the compiled loop, seconds); the
  starts' table from the tuning's record (docs/data/fair/fair.json).  Re-tuning is not
  repeated: it is the tool's job, and its record is what the knobs come from.
- ``spread`` (and its paired run, every law on the same 1,000 draws): the campaign's
  percentiles recomputed from its rows (docs/data/spread*/rows.csv.gz), after a spot check:
  every 500th draw is simulated again with its laws and must give the stored rows' numbers
  exactly.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uwarm_hil.reporting.key_numbers import Finding, Runs, findings_of, rewritten

FAIR = Path("docs/data/fair")
SPREAD = Path("docs/data/spread")
SPREAD_PAIRED = Path("docs/data/spread_paired")
SPOT_EVERY = 500


class StaleArtefact(Exception):
    """The stored output a table comes from no longer matches the code."""


@dataclass(frozen=True)
class TableEntry:
    name: str
    render: Callable[[Runs], str]
    fast: bool = False


def _cached(runs: Runs, key: tuple[Any, ...], make: Callable[[], Any]) -> Any:
    cache = runs._cache  # noqa: SLF001 -- the runs object is the one cache of a check
    if key not in cache:
        cache[key] = make()
    return cache[key]


def _compare(runs: Runs, measurement: str) -> str:
    from uwarm_hil.experiments.comparison import compare, render_markdown

    return _cached(runs, ("compare", measurement),
                   lambda: render_markdown(compare(measurement, 10.0)))  # type: ignore[arg-type]


def _fair(runs: Runs) -> str:
    from uwarm_hil.experiments.spread.fair import evaluate_tuned, render, with_operating_point

    def make() -> str:
        record = json.loads((runs.root / FAIR / "fair.json").read_text())
        tuned = json.loads((runs.root / FAIR / "tuned.json").read_text())
        results = {}
        for law, r in record["laws"].items():
            if tuned[law]["knobs"] != r["knobs"]:
                raise StaleArtefact(f"fair: {law}'s knobs differ between tuned.json and "
                                    "fair.json")
            results[law] = {**r, "evaluated": evaluate_tuned(law, r["knobs"],
                                                             record["duration_s"])}
        return render(with_operating_point(results, record["duration_s"]), record["starts"],
                      record["budget"], record["duration_s"])

    return _cached(runs, ("fair",), make)


def _spread(runs: Runs, where: Path = SPREAD, by_reference: bool = True) -> str:
    from uwarm_hil.experiments.spread import campaign as C
    from uwarm_hil.experiments.spread.report import render

    def make() -> str:
        folder = runs.root / where
        summary = json.loads((folder / "summary.json").read_text())
        rows = C.read_rows(folder / "rows.csv.gz")
        laws = summary["tuned"]
        picked = [r for r in rows if r["draw"] % SPOT_EVERY == 0]
        for law, knobs in laws.items():
            mine = [r for r in picked if r["law"] == law]
            again = C.run_rows([{k: r[k] for k in _DRAW_COLUMNS} for r in mine],
                               {law: knobs}, summary["duration_s"], label=f"spot check {law}")
            for old, r in zip(mine, again, strict=True):
                for k in ("error", "tv", "tv_steady", "max_error_mrad"):
                    if old[k] != r[k]:
                        raise StaleArtefact(f"spread: draw {r['draw']}, {law}: {k} "
                                            f"{old[k]!r} stored, {r[k]!r} now")
        return render({**summary, "laws": C.summarise(rows), "paired": C.paired(rows)},
                      by_reference)

    return _cached(runs, ("spread", str(where)), make)


_DRAW_COLUMNS = ("draw", "plant", "m1", "m2", "added_mass_scale", "buoyancy_scale", "cd1",
                 "cd2", "kc1", "kc2", "kv1", "kv2", "l1", "l2", "r1", "r2", "rho", "current",
                 "direction_deg", "gm_sigma", "gm_seed", "reference", "shape", "ref0", "ref1",
                 "ref2", "ref3", "ref4")

KEY_TABLES: tuple[TableEntry, ...] = (
    TableEntry("compare, ideal sensing", lambda r: _compare(r, "ideal")),
    TableEntry("compare, encoder sensing", lambda r: _compare(r, "encoder")),
    TableEntry("fair comparison", _fair),
    TableEntry("spread campaign", _spread),
    TableEntry("spread campaign, paired", lambda r: _spread(r, SPREAD_PAIRED, False)),
)


def _block(name: str) -> re.Pattern[str]:
    return re.compile(r"(<!-- table: " + re.escape(name) + r" -->\n)(.*?)(<!-- end table -->)",
                      re.S)


def _located(text: str, entry: TableEntry) -> re.Match[str] | str:
    found = list(_block(entry.name).finditer(text))
    if len(found) != 1:
        return f"its markers are found {len(found)} times in RESULTS.md, expected once"
    return found[0]


def _first_difference(old: str, new: str) -> str:
    a, b = old.strip().splitlines(), new.strip().splitlines()
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return f"line {i + 1}: {x!r} -> {y!r}"
    return f"{len(a)} lines -> {len(b)} lines"


def check_tables(text: str, runs: Runs, entries: tuple[TableEntry, ...] = KEY_TABLES
                 ) -> list[Finding]:
    def judge(entry: TableEntry, match: re.Match[str]) -> str:
        try:
            new = entry.render(runs)
        except (StaleArtefact, FileNotFoundError) as exc:
            return f"stale: {exc}"
        old = match.group(2)
        return "" if old.strip() == new.strip() else "stale: " + _first_difference(old, new)

    return findings_of(text, entries, _located, judge)


def rewrite_tables(text: str, runs: Runs, entries: tuple[TableEntry, ...] = KEY_TABLES) -> str:
    def splice(entry: TableEntry, match: re.Match[str]) -> tuple[int, int, str]:
        return match.start(2), match.end(2), entry.render(runs).strip() + "\n"

    return rewritten(text, entries, _located, splice)
