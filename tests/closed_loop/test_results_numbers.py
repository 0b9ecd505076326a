"""RESULTS.md's key numbers against the code: every registered number is found in the file,
and the fast entries are recomputed (seconds of simulation) and must match what it prints.

The whole set is checked by ``uwarm-hil results --check`` (about 1.5 min); this keeps the
suite fast while a stale number among the fast entries, or any registered text that went
missing, fails here.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from uwarm_hil.reporting.key_numbers import KEY_NUMBERS, Runs, check, pattern, rewrite

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "RESULTS.md"
FAST = tuple(e for e in KEY_NUMBERS if e.fast)


@pytest.fixture(scope="module")
def runs() -> Runs:
    return Runs(ROOT)  # cached across the tests below: each simulation runs once


def test_every_key_number_is_found_once_in_results_md() -> None:
    text = RESULTS.read_text()
    counts = {e.name: len(pattern(e.template).findall(text)) for e in KEY_NUMBERS}
    assert all(n == 1 for n in counts.values()), counts
    assert FAST, "no entry for the suite to recompute"


def test_the_fast_key_numbers_are_current(runs) -> None:
    findings = check(RESULTS.read_text(), runs, FAST)
    assert [f for f in findings if f.problem] == []


def test_a_stale_number_is_reported_and_rewritten(runs) -> None:
    text = RESULTS.read_text()
    current = "× 1 → 0.362 %; the 20 s table's"
    assert text.count(current) == 1
    # the number issue 25 found wrong
    stale = text.replace(current, "× 1 → 0.28 %; the 20 s table's")
    problems = [f.problem for f in check(stale, runs, FAST) if f.problem]
    assert problems == ["stale: 0.28 -> 0.362"]
    assert rewrite(stale, runs, FAST) == text


def test_a_missing_results_file_is_refused_with_exit_2(tmp_path, capsys) -> None:
    from uwarm_hil.cli import main

    assert main(["results", "--check", "--file", str(tmp_path / "nothing.md")]) == 2
    assert "is not a file" in capsys.readouterr().err
