"""RESULTS.md's regenerated tables (``uwarm_hil.reporting.key_tables``): each table's markers are in
the file once; a changed table is reported with its first differing line and rewritten; the
spread campaign's stored rows are spot-checked against a new simulation, and a row that the
code no longer gives is reported.  Cost: one 0.5 s kernel run (plus a cold numba compile)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uwarm_hil.reporting.key_numbers import Runs
from uwarm_hil.reporting.key_tables import (
    KEY_TABLES,
    SPREAD,
    TableEntry,
    check_tables,
    rewrite_tables,
)
from uwarm_hil.simulation.batch import jit

ROOT = Path(__file__).resolve().parents[2]


def test_every_table_has_its_markers_once_in_results_md() -> None:
    text = (ROOT / "RESULTS.md").read_text()
    for e in KEY_TABLES:
        assert text.count(f"<!-- table: {e.name} -->") == 1, e.name
    assert text.count("<!-- end table -->") == len(KEY_TABLES)


def test_a_changed_table_is_reported_and_rewritten(tmp_path) -> None:
    entry = TableEntry("t", lambda r: "| a | b |\n|---|---|\n| 1 | 2 |")
    good = "x\n<!-- table: t -->\n| a | b |\n|---|---|\n| 1 | 2 |\n<!-- end table -->\ny\n"
    stale = good.replace("| 1 | 2 |", "| 1 | 3 |")
    runs = Runs(tmp_path)
    assert [f.problem for f in check_tables(good, runs, (entry,))] == [""]
    (f,) = check_tables(stale, runs, (entry,))
    assert f.problem == "stale: line 3: '| 1 | 3 |' -> '| 1 | 2 |'"
    assert rewrite_tables(stale, runs, (entry,)) == good
    (missing,) = check_tables("no markers", runs, (entry,))
    assert "found 0 times" in missing.problem


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed")
def test_the_spread_rows_are_spot_checked_against_the_code(tmp_path) -> None:
    from uwarm_hil.experiments.spread import campaign as C
    from uwarm_hil.experiments.spread import draws as D

    knobs = {"gain": 2.0, "lam": 10.0, "phi": 0.3}
    rows = C.run_rows(D.draw(1, 5, 0.5), {"smc_boundary": knobs}, 0.5)
    folder = tmp_path / SPREAD
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps(
        {"n": 1, "seed": 5, "duration_s": 0.5, "tuned": {"smc_boundary": knobs}}))
    C.write_rows(folder / "rows.csv.gz", rows)
    spread = next(e for e in KEY_TABLES if e.name == "spread campaign")
    table = spread.render(Runs(tmp_path))
    text = f"<!-- table: {spread.name} -->\n{table}\n<!-- end table -->\n"
    assert [f.problem for f in check_tables(text, Runs(tmp_path), (spread,))] == [""]
    rows[0]["tv"] += 1e-9  # a stored number the code does not give
    C.write_rows(folder / "rows.csv.gz", rows)
    (f,) = check_tables(text, Runs(tmp_path), (spread,))
    assert f.problem.startswith("stale: spread: draw 0, smc_boundary: tv")


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed")
def test_compare_through_the_batch_simulator_is_the_scalar_simulation() -> None:
    from uwarm_hil.experiments.comparison import EVALUATION, _run, candidates, run_jobs

    law = candidates("smc_boundary")[5][1]
    jobs = [(law, case, m, 0.5) for case in EVALUATION[1:3] for m in ("ideal", "encoder")]
    fast = run_jobs(jobs, 1, "test")
    for job, f in zip(jobs, fast, strict=True):
        slow = _run(job)
        assert f["tv"] == slow["tv"] and f["max_error_mrad"] == slow["max_error_mrad"]
        assert f["error"] == pytest.approx(slow["error"], rel=1e-12)
